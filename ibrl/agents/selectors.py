"""Neighbour selection: the K largest scores, overall or per next action."""

from __future__ import annotations

import numpy as np

from ibrl.core.errors import ConfigError
from ibrl.core.params import Params
from ibrl.core.protocols import Neighbourhood
from ibrl.core.selection import select_top_k, top_k  # noqa: F401  (top_k: re-exported)


class TopKSelector(Params):
    """The ``k`` nearest instances by score (ties towards the most recent).

    ``pool="global"`` (WNNM): the ``k`` nearest overall; every action uses
    the same neighbours.  ``pool="per_action"`` (NSM): for each action ``a``,
    the ``k`` nearest among the instances whose *next* action was ``a``
    (instances that close an episode have no next action and never vote).
    """

    def __init__(self, k: int = 8, pool: str = "global"):
        self.k = k
        self.pool = pool

    def validate(self) -> None:
        """Raise ConfigError if ``k`` or ``pool`` is invalid."""
        if isinstance(self.k, bool) or not isinstance(self.k, (int, np.integer)) or self.k < 1:
            raise ConfigError(f"selector: k must be an integer >= 1, got {self.k!r}")
        if self.pool not in ("global", "per_action"):
            raise ConfigError(f"selector: pool must be 'global' or 'per_action', got {self.pool!r}")

    def top_k_request(self) -> tuple[int, str] | None:
        """``(k, pool)``: what a metric's ``top_k(chain, k, pool)`` must match to stand in for :meth:`select`.

        None for a subclass that overrides :meth:`select` (its choice is no
        longer "the top k of the pool").
        """
        if type(self).select is not TopKSelector.select:
            return None
        return int(self.k), self.pool

    def select(self, chain, positions: np.ndarray, scores: np.ndarray) -> Neighbourhood:
        """Neighbours of the newest instance from ``Metric.sparse_scores`` output.

        ``positions`` (int64, ascending, offsets from ``chain.start``) and
        ``scores`` (float64, > 0).  Returns time ids, ordered as
        :func:`~ibrl.core.selection.select_top_k` says.
        """
        return select_top_k(chain, positions, scores, int(self.k), self.pool)
