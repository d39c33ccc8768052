"""History metrics: ``nsm``, ``wnnm`` (hard match) and ``rbf``, ``hamming``, ``window_rbf`` (kernels).

``make_metric(name, **params)`` builds one by registry name; third-party
metrics registered in the entry-point group ``ibrl.metrics`` are found the
same way.
"""

from __future__ import annotations

from ibrl.core.registry import METRICS
from ibrl.metrics.base import HistoryMetric, HistoryQuery, HistoryState
from ibrl.metrics.hard_match import HardMatchMetric, HardMatchScratch, NSMMetric, WNNMMetric
from ibrl.metrics.top_k_path import HardMatchState
from ibrl.metrics.kernel import HammingMetric, KernelMetric, RBFMetric
from ibrl.metrics.window_kernel import WindowRBFMetric

METRICS.register("nsm", NSMMetric)
METRICS.register("wnnm", WNNMMetric)
METRICS.register("rbf", RBFMetric)
METRICS.register("hamming", HammingMetric)
METRICS.register("window_rbf", WindowRBFMetric)


def make_metric(name: str, **params):
    """Build the metric registered as ``name`` with ``params``; unknown names list the available ones."""
    return METRICS.get(name)(**params)


__all__ = [
    "HistoryMetric",
    "HistoryState",
    "HistoryQuery",
    "HardMatchMetric",
    "HardMatchState",
    "HardMatchScratch",
    "KernelMetric",
    "NSMMetric",
    "WNNMMetric",
    "RBFMetric",
    "HammingMetric",
    "WindowRBFMetric",
    "make_metric",
    "METRICS",
]
