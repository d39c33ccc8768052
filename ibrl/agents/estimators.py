"""Action-value estimates from neighbours: similarity-weighted (WNNM eq. 1) or plain mean (NSM)."""

from __future__ import annotations

import math

import numpy as np

from ibrl.agents import _kernels
from ibrl.core.errors import ConfigError
from ibrl.core.params import Params
from ibrl.core.protocols import Neighbourhood
from ibrl.core.sums import sequential_sum


#: the ``fallback`` that follows the values read: the largest estimate made from neighbours so far
MAX_SEEN = "max_seen"


class _MeanEstimator(Params):
    weighted: bool

    def validate(self) -> None:
        if isinstance(self.fallback, str):
            if self.fallback != MAX_SEEN:
                raise ConfigError(f"estimator: fallback must be a finite number or {MAX_SEEN!r}, got {self.fallback!r}")
        elif isinstance(self.fallback, bool) or not math.isfinite(float(self.fallback)):
            raise ConfigError(f"estimator: fallback must be finite, got {self.fallback}")

    def fallback_value(self) -> float:
        """The value an action without neighbours gets now (``max_seen``: the largest estimate so far, 0 before any)."""
        if self.fallback == MAX_SEEN:
            return getattr(self, "_max_seen", 0.0)
        return float(self.fallback)

    def estimate(self, chain, neighbourhood: Neighbourhood) -> np.ndarray:
        """float64 vector of length ``n_actions``; :meth:`fallback_value` for an action without neighbours."""
        q = self._estimate(chain, neighbourhood, self.fallback_value())
        if self.fallback == MAX_SEEN:
            seen = [q[a] for a in range(chain.n_actions) if neighbourhood_size(neighbourhood, a)]
            if seen:
                self._max_seen = max(self.fallback_value(), max(float(v) for v in seen))
        return q

    def _estimate(self, chain, neighbourhood: Neighbourhood, fallback: float) -> np.ndarray:
        if neighbourhood.pooled:
            ids, w = neighbourhood.members(0)
            if ids.shape[0] == 0:
                return np.full(chain.n_actions, fallback)
            rows = chain.q_buf.take(chain.slot_of(ids), axis=0)  # q_buf[slots], gathered faster
            if not self.weighted:
                return rows.mean(axis=0)
            # w.dot(rows): the same cblas_dgemv call as w @ rows (numpy's dot and matmul both pass a
            # C-contiguous (K, A) matrix as RowMajor/Trans), with less dispatch around it
            return w.dot(rows) * (1.0 / sequential_sum(w.tolist()))
        if not self.weighted and _kernels.ENABLED:
            ids, _, bounds = neighbourhood.flat()
            return _kernels.uniform_means(chain.q_buf, ids, bounds, chain.capacity or 0, fallback)
        q = [fallback] * chain.n_actions
        for a, ids in enumerate(neighbourhood.ids):
            if ids.shape[0]:
                vals = chain.q_buf[:, a][chain.slot_of(ids)]
                if self.weighted:
                    w = neighbourhood.scores[a]
                    q[a] = float(w @ vals) / sequential_sum(w.tolist())
                else:
                    q[a] = sequential_sum(vals.tolist()) / ids.shape[0]  # the kernel's order
        return np.array(q)


def neighbourhood_size(neighbourhood: Neighbourhood, action: int) -> int:
    """How many neighbours estimate ``action`` (a pooled neighbourhood: its one pool)."""
    if neighbourhood.pooled:
        return int(neighbourhood.members(0)[0].shape[0])
    return int(neighbourhood.ids[action].shape[0])


class WeightedMean(_MeanEstimator):
    """``Q(s_t, a) = sum_i d_i Q(s_i, a) / sum_i d_i`` over the neighbours (seed, eq. 1).

    ``fallback``: the value of an action with no neighbours, a finite float
    (0: neutral; a high value makes unexplored situations optimistic) or
    ``"max_seen"``: the largest estimate this estimator has made from
    neighbours so far (0 before any), optimistic on the scale of the
    returns the task actually pays, whatever their sign (a fixed +100 on a
    task paying -1 a step values every unvisited action above anything the
    task can pay).  The fallback is for choosing actions: the return rules
    (``mc``, ``nstep``) cap what they bootstrap from at the most the chain's
    rewards could pay (``r_max / (1 - gamma)``, or ``r_max`` if negative), so it is not carried back into the
    values as if paid.
    With a compact metric (``rbf``) an instance farther than its reach from
    every stored one has no neighbours at all; the ``kernel`` presets set
    ``fallback=100`` (``1 / (1 - gamma)`` for rewards <= 1 at gamma 0.99) so
    such instances are tried rather than avoided: on CartPole-v1 (seeds
    100-109) ``max_seen`` gave 132 against 184 (docs/results/continuous).
    """

    weighted = True

    def __init__(self, fallback: float | str = 0.0):
        self.fallback = fallback


class UniformMean(_MeanEstimator):
    """``Q(s_t, a)`` = plain mean of the neighbours' values (McCallum's NSM vote); ``fallback`` as for WeightedMean."""

    weighted = False

    def __init__(self, fallback: float | str = 0.0):
        self.fallback = fallback
