"""Action-value estimates from neighbours: similarity-weighted (WNNM eq. 1) or plain mean (NSM)."""

from __future__ import annotations

import math

import numpy as np

from ibrl.agents import _kernels
from ibrl.core.errors import ConfigError
from ibrl.core.params import Params
from ibrl.core.protocols import Neighbourhood


class _MeanEstimator(Params):
    weighted: bool

    def validate(self) -> None:
        if not math.isfinite(float(self.fallback)):
            raise ConfigError(f"estimator: fallback must be finite, got {self.fallback}")

    def estimate(self, chain, neighbourhood: Neighbourhood) -> np.ndarray:
        """float64 vector of length ``n_actions``; ``fallback`` for an action without neighbours."""
        if neighbourhood.pooled:
            ids, w = neighbourhood.members(0)
            if ids.shape[0] == 0:
                return np.full(chain.n_actions, float(self.fallback))
            rows = chain.q_buf.take(chain.slot_of(ids), axis=0)  # q_buf[slots], gathered faster
            if not self.weighted:
                return rows.mean(axis=0)
            # w.dot(rows): the same cblas_dgemv call as w @ rows (numpy's dot and matmul both pass a
            # C-contiguous (K, A) matrix as RowMajor/Trans), with less dispatch around it
            return w.dot(rows) * (1.0 / sum(w.tolist()))
        if not self.weighted and _kernels.ENABLED:
            ids, _, bounds = neighbourhood.flat()
            return _kernels.uniform_means(chain.q_buf, ids, bounds, chain.capacity or 0, float(self.fallback))
        q = [float(self.fallback)] * chain.n_actions
        for a, ids in enumerate(neighbourhood.ids):
            if ids.shape[0]:
                vals = chain.q_buf[:, a][chain.slot_of(ids)]
                if self.weighted:
                    w = neighbourhood.scores[a]
                    q[a] = float(w @ vals) / sum(w.tolist())
                else:
                    q[a] = _kernels.sequential_sum(vals.tolist()) / ids.shape[0]  # the kernel's order
        return np.array(q)


class WeightedMean(_MeanEstimator):
    """``Q(s_t, a) = sum_i d_i Q(s_i, a) / sum_i d_i`` over the neighbours (seed, eq. 1).

    ``fallback`` (finite float): the value of an action with no neighbours
    (0: neutral; a high value makes unexplored situations optimistic).  With
    a compact metric (``rbf``) an instance farther than its reach from every
    stored one has no neighbours at all; the ``kernel`` preset sets
    ``fallback=10`` (``1 / (1 - gamma)`` for rewards <= 1 at gamma 0.9) so
    such instances are tried rather than avoided.
    """

    weighted = True

    def __init__(self, fallback: float = 0.0):
        self.fallback = fallback


class UniformMean(_MeanEstimator):
    """``Q(s_t, a)`` = plain mean of the neighbours' values (McCallum's NSM vote); ``fallback`` as for WeightedMean."""

    weighted = False

    def __init__(self, fallback: float = 0.0):
        self.fallback = fallback
