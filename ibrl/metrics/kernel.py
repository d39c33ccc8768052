"""Kernel history metrics: a soft ``cond`` with geometric decay.

    d_t[i] = k(s_i, s_t) + decay * d_{t-1}[i-1]      (carry 0 across episode starts)

with ``k`` in [0, 1].  ``hamming`` (discrete features, partial agreement
counts) gives every stored instance a score, so its step is a dense O(N)
pass.  ``rbf`` (continuous features) is *compact*: its Gaussian is cut at
``cutoff`` bandwidths and its history sum at ``horizon`` aligned steps, so
a step's candidates are the instances within reach, found through a
:class:`~ibrl.metrics.neighbour_index.RadiusIndex` (a tree block plus a
scanned tail): sublinear in the chain, and exact with respect to the
definition (the brute-force reference gives the same scores).
``decay`` in [0, 1) bounds the scores by ``1 / (1 - decay)``.
"""

from __future__ import annotations

import abc
import math

import numpy as np

from ibrl.core.errors import ConfigError
from ibrl.core.state_io import state_class
from ibrl.metrics.base import _EMPTY_IDS, _EMPTY_VALS, HistoryMetric, _check_flag, _is_number
from ibrl.metrics.neighbour_index import RadiusIndex, sq_dist, sq_norm


def gaussian(sq: np.ndarray, h) -> np.ndarray:
    """The Gaussian kernel ``exp(-sq / 2h²)`` of squared distances ``sq`` at bandwidth(s) ``h`` (every path's one formula)."""
    return np.exp(sq * (-0.5 / (h * h)))


def gaussian_in_reach(sq: np.ndarray, h, cutoff: float) -> np.ndarray:
    """:func:`gaussian`, and 0 beyond the reach ``cutoff * h``."""
    radius = cutoff * h
    return np.where(sq <= radius * radius, gaussian(sq, h), 0.0)


class KernelMetric(HistoryMetric):
    """Base of the kernel metrics: implement :meth:`kernel` (and, for speed, a vectorised :meth:`pair_kernel`).

    Subclasses store ``decay`` (in [0, 1)) and ``match_action`` (bool).
    """

    def validate(self) -> None:
        super().validate()
        if not (_is_number(self.decay) and 0.0 <= self.decay < 1.0):
            raise ConfigError(f"{type(self).__name__}: decay must be a number in [0, 1), got {self.decay!r}")
        _check_flag(self, "match_action")

    @abc.abstractmethod
    def kernel(self, chain, cand_feats: np.ndarray, cand_actions: np.ndarray, slot: int, t: int | None = None) -> np.ndarray:
        """``k(i, t)`` in [0, 1] for candidate rows (features ``(m, n_features)``, actions ``(m,)``) against ``slot``; float64 ``(m,)``.

        ``t`` is the time id held in ``slot`` (for kernels that change with time; ignored by default).
        """

    def anchor_kernel(self, chain, cand_feats: np.ndarray, cand_actions: np.ndarray, features: np.ndarray,
                      action: int, t: int | None = None) -> np.ndarray:
        """:meth:`kernel` against any anchor instance (``features``, ``action``, time id ``t``), stored or not (a rollout's).

        Optional: a subclass that implements it (the built-in ones make
        :meth:`kernel` call it) gets the dense query path; otherwise
        queries take the reference fallback of :meth:`HistoryMetric.query_advance`.
        """
        raise NotImplementedError

    def uses_rewards(self) -> bool:
        return False

    query_keeps = 1

    def query_advance(self, chain, query, prev_ids, prev_scores):
        """The dense step for a rollout instance: every held instance is a candidate (read only)."""
        if type(self).anchor_kernel is KernelMetric.anchor_kernel:
            return super().query_advance(chain, query, prev_ids, prev_scores)
        floor, end = chain.start, chain.end
        n = end - floor
        if n <= 0:
            return _EMPTY_IDS, _EMPTY_VALS
        feats, actions = self._candidates(chain, floor, end)
        action, features, _ = query.newest
        vals = self.anchor_kernel(chain, feats, actions, features, action, query.t)
        if action != -1 and prev_scores.shape[0] and self.decay:
            carried = np.zeros(n)  # every held id scored at t-1 too: d_{q,t-1}[i-1] is the previous vector shifted
            carried[1:] = prev_scores[:-1]
            carried[actions == -1] = 0.0
            vals = vals + self.decay * carried
        return np.arange(floor, end, dtype=np.int64), vals

    def pair_kernel(self, chain, si: np.ndarray, st: np.ndarray, t_ids: np.ndarray | None = None) -> np.ndarray:
        """``k`` for each pair of slots ``(si[j], st[j])`` (``t_ids``: the time ids in ``st``): float64 ``(len(si),)``."""
        t_ids = [None] * len(si) if t_ids is None else t_ids
        return np.array([self.kernel(chain, chain.features_buf[a : a + 1], chain.actions_buf[a : a + 1], b, u)[0]
                         for a, b, u in zip(si, st, t_ids)])

    def _candidates(self, chain, floor: int, t: int):
        if chain.capacity is None or t <= chain.capacity:
            return chain.features_buf[floor:t], chain.actions_buf[floor:t]
        slots = chain.slot_of(np.arange(floor, t))
        return chain.features_buf[slots], chain.actions_buf[slots]

    def advance(self, chain, t: int, prev_ids: np.ndarray, prev_scores: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        floor = chain.start
        n = t - floor
        if n <= 0:
            return _EMPTY_IDS, _EMPTY_VALS
        feats, actions = self._candidates(chain, floor, t)
        s_t = chain.slot_of(t)
        vals = self.kernel(chain, feats, actions, s_t, t)
        if chain.actions_buf[s_t] != -1 and prev_scores.shape[0] and self.decay:
            # prev_ids is contiguous (every candidate gets a score), starting at prev_floor;
            # carried[j] (id floor + j) = d_{t-1}[floor + j - 1], stored at prev index floor + j - 1 - prev_floor
            prev_vals, prev_floor = prev_scores, int(prev_ids[0])
            carried = np.zeros(n)
            lo = floor - 1 - prev_floor
            src_lo, dst_lo = max(lo, 0), max(-lo, 0)
            count = min(prev_vals.shape[0] - src_lo, n - dst_lo)
            if count > 0:
                carried[dst_lo : dst_lo + count] = prev_vals[src_lo : src_lo + count]
            carried[actions == -1] = 0.0
            vals = vals + self.decay * carried
        return np.arange(floor, t, dtype=np.int64), vals

    def reference_scores(self, chain) -> np.ndarray:
        """Brute force, vectorised over candidates: walk every pair ``(i-k, t-k)`` back, k = 0, 1, ..."""
        t = chain.newest
        n = max(len(chain) - 1, 0)
        out = np.zeros(n)
        if n == 0:
            return out
        ids = np.arange(chain.start, t, dtype=np.int64)
        anchor = np.full(n, t, dtype=np.int64)
        if not self.include_current:
            keep = (chain.actions_buf[chain.slot_of(ids)] != -1) & (ids - 1 >= chain.start)
            if chain.is_episode_start(t):
                keep[:] = False
            ids, anchor, out_idx = ids[keep] - 1, anchor[keep] - 1, np.flatnonzero(keep)
        else:
            out_idx = np.arange(n)
        scale, depth, horizon = 1.0, 0, getattr(self, "horizon", None)
        while ids.shape[0] and scale > 0.0 and (horizon is None or depth < horizon):
            depth += 1
            si, st = chain.slot_of(ids), chain.slot_of(anchor)
            a_i, a_t = chain.actions_buf[si], chain.actions_buf[st]
            diff_k = self.pair_kernel(chain, si, st, anchor)
            out[out_idx] += scale * diff_k
            alive = (a_i != -1) & (a_t != -1) & (ids - 1 >= chain.start)
            ids, anchor, out_idx = ids[alive] - 1, anchor[alive] - 1, out_idx[alive]
            scale *= self.decay
        return out

    def reference_score(self, chain, i: int, t: int) -> float:
        total, scale, depth, horizon = 0.0, 1.0, 0, getattr(self, "horizon", None)
        while i >= chain.start and (horizon is None or depth < horizon):
            depth += 1
            si, st = chain.slot_of(i), chain.slot_of(t)
            k = self.kernel(chain, chain.features_buf[si : si + 1], chain.actions_buf[si : si + 1], st, t)
            total += scale * float(k[0])
            if chain.actions_buf[si] == -1 or chain.actions_buf[st] == -1:
                break
            scale *= self.decay
            if scale == 0.0:
                break
            i, t = i - 1, t - 1
        return total


class RBFMetric(KernelMetric):
    """Compact Gaussian kernel on the features times an action-equality factor, summed over ``horizon`` steps.

    ``k(i, t) = exp(-||o_i - o_t||^2 / (2 h(t)^2)) * [a_i == a_t]`` when
    ``||o_i - o_t|| <= cutoff * h(t)``, else 0 (the action factor is
    dropped when ``match_action=False``), and

        d(i, t) = sum_{j < J} decay^j k(i - j, t - j)

    where ``J <= horizon`` stops at the first episode start of either
    history (the term at the start included), as the recurrence of the
    module docstring with its carry cut after ``horizon`` steps.

    Reach.  The kernel's width at anchor time id ``u`` is ``h(u) = bandwidth
    * min(1, 1000 / (u + 1)) ** shrink`` (:meth:`width`; ``shrink=0``: fixed).
    A fixed reach holds a fixed *fraction* of a stationary stream, so its
    candidates grow with the chain; ``shrink = 1 / n_features`` keeps their
    expected number flat (the reach shrinks as the density grows), like a
    nearest-neighbour rule, while staying a fixed function of ``(i, t)``.

    Units.  ``bandwidth`` is in the units of the encoded features.  On a
    ``Box`` env give the agent ``obs_scale="robust"`` (the ``kernel``
    preset does), so every feature is in robust standard deviations and one
    bandwidth means the same thing on every env; raw readings otherwise.

    Empty neighbourhoods.  An instance farther than ``cutoff * h(t)``
    from every stored one (with its action) has no candidates: its scores
    are all 0 and the estimator's ``fallback`` values it (the ``kernel``
    preset's is optimistic, so new regions get explored).

    Parameters (invalid values raise ConfigError at construction):
    ``bandwidth`` > 0; ``decay`` in [0, 1); ``horizon`` int >= 1;
    ``cutoff`` > 0 (in bandwidths; ``exp(-cutoff^2 / 2)`` is the smallest
    non-zero ``k``); ``shrink`` in [0, 1]; ``match_action``,
    ``include_current`` bools.
    """

    #: index tuning (not parameters: they change the cost, never the scores); see RadiusIndex
    index_backend = "auto"
    index_tail = 256
    index_growth = 4.0

    #: instances before the bandwidth starts to shrink
    SHRINK_FROM = 1000.0

    # Defaults chosen on CartPole-v1 seeds 100-101 (docs/results/continuous): horizon 1 (a Markov
    # env needs no history; raise it for aliased ones), reach 1.5 robust sd shrinking as t^-1/4
    # (bandwidth 0.5: with the kernel preset's Monte-Carlo returns, 242 against 140 for 0.25).
    def __init__(self, bandwidth: float = 0.5, decay: float = 0.5, horizon: int = 1, cutoff: float = 3.0,
                 shrink: float = 0.25, match_action: bool = True, include_current: bool = True):
        self.bandwidth = bandwidth
        self.shrink = shrink
        self.decay = decay
        self.horizon = horizon
        self.cutoff = cutoff
        self.match_action = match_action
        self.include_current = include_current

    def validate(self) -> None:
        super().validate()
        if not (_is_number(self.bandwidth) and self.bandwidth > 0 and math.isfinite(self.bandwidth)):
            raise ConfigError(f"rbf: bandwidth must be a positive number, got {self.bandwidth!r}")
        if isinstance(self.horizon, bool) or not isinstance(self.horizon, (int, np.integer)) or self.horizon < 1:
            raise ConfigError(f"rbf: horizon must be an integer >= 1, got {self.horizon!r}")
        if not (_is_number(self.cutoff) and self.cutoff > 0 and math.isfinite(self.cutoff)):
            raise ConfigError(f"rbf: cutoff must be a positive number (in bandwidths), got {self.cutoff!r}")
        if not (_is_number(self.shrink) and 0 <= self.shrink <= 1):
            raise ConfigError(f"rbf: shrink must be a number in [0, 1], got {self.shrink!r}")

    def scores_are_positive(self) -> bool:
        return True

    def width(self, t) -> float | np.ndarray:
        """The bandwidth at anchor time id(s) ``t``: ``bandwidth * min(1, SHRINK_FROM / (t + 1)) ** shrink``."""
        t = np.asarray(t, dtype=np.float64)
        return float(self.bandwidth) * np.minimum(1.0, self.SHRINK_FROM / (t + 1.0)) ** float(self.shrink)

    def _width_at(self, t: int) -> float:
        """:meth:`width` of one time id, without numpy's scalar overhead (the same float: see the tests)."""
        return float(self.bandwidth) * min(1.0, self.SHRINK_FROM / (t + 1.0)) ** float(self.shrink)

    def _k(self, sq: np.ndarray, h) -> np.ndarray:
        return gaussian_in_reach(sq, h, float(self.cutoff))

    def kernel(self, chain, cand_feats, cand_actions, slot, t=None):
        return self.anchor_kernel(chain, cand_feats, cand_actions, chain.features_buf[slot], chain.actions_buf[slot], t)

    def anchor_kernel(self, chain, cand_feats, cand_actions, features, action, t=None):
        if t is None:
            raise ValueError("rbf: kernel() needs the anchor's time id t (the bandwidth depends on it)")
        k = self._k(sq_dist(cand_feats.astype(np.float64, copy=False), features.astype(np.float64)),
                    float(self.width(t)))
        if self.match_action:
            k *= cand_actions == action
        return k

    def pair_kernel(self, chain, si, st, t_ids=None):
        diff = chain.features_buf[si].astype(np.float64) - chain.features_buf[st].astype(np.float64)
        k = self._k(sq_norm(diff), self.width(t_ids))
        if self.match_action:
            k *= chain.actions_buf[si] == chain.actions_buf[st]
        return k

    # ------------------------------------------------------------ fast path
    def start_chain(self, chain) -> "RBFScratch":
        return RBFScratch(RadiusIndex(self.index_backend, self.index_tail, self.index_growth))

    @staticmethod
    def scratch_from_legacy(legacy: dict) -> "RBFScratch | None":
        """The scratch of an rbf metric saved before bound states (its ``_index``, ``_ep``, ``_ring``), or None."""
        if "_index" not in legacy:
            return None
        scratch = RBFScratch.__new__(RBFScratch)
        scratch.__setstate__({"index": legacy["_index"], "ep": legacy.get("_ep", np.zeros(1024, dtype=np.int64)),
                              "ring": legacy.get("_ring", [])})
        return scratch

    def _direct(self, chain, t: int, index: RadiusIndex) -> tuple[np.ndarray, np.ndarray]:
        buf, cap = chain.features_buf, chain.capacity
        s_t = t if cap is None else t % cap
        x = buf[s_t].astype(np.float64)
        h = self._width_at(t)

        def read(a, b):  # features of time ids a .. b - 1: a view unless the window wraps
            if cap is None:
                return buf[a:b]
            sa = a % cap
            return buf[sa : sa + b - a] if sa + b - a <= cap else buf[np.arange(a, b) % cap]

        actions = chain.actions_buf
        if self.match_action:  # the index keeps only the candidates with the anchor's action
            ids, sq = index.query(read, x, float(self.cutoff) * h, chain.start, t, actions, cap or 0,
                                        int(actions[s_t]))
        else:
            ids, sq = index.query(read, x, float(self.cutoff) * h, chain.start, t)
        return ids, gaussian(sq, h)

    def advance(self, chain, t: int, prev_ids: np.ndarray, prev_scores: np.ndarray,
                scratch: "RBFScratch") -> tuple[np.ndarray, np.ndarray]:
        if self.horizon == 1:  # d = k: no history to carry
            ids, k = self._direct(chain, t, scratch.index)
            return (ids, k) if ids.shape[0] else (_EMPTY_IDS, _EMPTY_VALS)
        if t >= scratch.ep.shape[0]:
            scratch.ep = np.concatenate([scratch.ep, np.zeros(max(t + 1, scratch.ep.shape[0]), dtype=np.int64)])
        opens = chain.actions_buf[chain.slot_of(t)] == -1 or t == chain.start
        ep = scratch.ep
        ep[t] = t if opens else ep[t - 1]
        ring = scratch.ring
        ring.append(self._direct(chain, t, scratch.index))
        if len(ring) > self.horizon:
            del ring[0]
        return self._sum_lags(ring, t - int(ep[t]), chain.start, t, ep.__getitem__)

    def _sum_lags(self, ring: list, max_lag: int, floor: int, end: int, episode_of) -> tuple[np.ndarray, np.ndarray]:
        """``d[i] = sum_j decay^j k(i - j, t - j)`` from the direct matches ``ring`` (newest last), lags ``j <= max_lag``.

        A lag-``j`` match of candidate ``u`` counts for ``i = u + j`` when
        ``floor <= i < end`` and ``u``, ``i`` share an episode
        (``episode_of``: time ids -> an episode label).
        """
        pieces_ids, pieces_w, scale = [], [], 1.0
        for j in range(len(ring)):
            if j > max_lag or scale == 0.0:
                break
            ids_u, k_u = ring[-1 - j]
            if ids_u.shape[0]:
                if j:
                    i = ids_u + j
                    keep = (i >= floor) & (i < end)
                    keep[keep] = episode_of(ids_u[keep]) == episode_of(i[keep])
                    i, w = i[keep], k_u[keep] * scale
                else:
                    i, w = ids_u, k_u
                pieces_ids.append(i)
                pieces_w.append(w)
            scale *= self.decay
        if not pieces_ids:
            return _EMPTY_IDS, _EMPTY_VALS
        if len(pieces_ids) == 1:
            return pieces_ids[0], pieces_w[0]
        uniq, inverse = np.unique(np.concatenate(pieces_ids), return_inverse=True)
        return uniq, np.bincount(inverse, weights=np.concatenate(pieces_w), minlength=uniq.shape[0])

    def query_advance(self, chain, query, prev_ids, prev_scores, scratch=None):
        """A rollout instance's direct matches by a scan of the held instances, then the step's lag sum.

        A scan, not the radius index: a query on the index merges its tail
        into blocks, and a query must leave the metric as it found it.
        """
        floor, end = chain.start, chain.end
        if end - floor <= 0:
            return _EMPTY_IDS, _EMPTY_VALS
        action, features, _ = query.newest
        feats, actions = self._candidates(chain, floor, end)
        k = self.anchor_kernel(chain, feats, actions, features, action, query.t)  # 0 out of reach (or action)
        within = np.flatnonzero(k > 0)
        direct = (within + floor, k[within])
        ids = direct[0]
        if self.horizon == 1:
            return direct if ids.shape[0] else (_EMPTY_IDS, _EMPTY_VALS)
        ring = query.carry = [] if query.carry is None else query.carry  # this episode's direct matches
        ring.append(direct)
        if len(ring) > self.horizon:
            del ring[0]
        episodes = chain.episodes_buf
        return self._sum_lags(ring, len(ring) - 1, floor, end, lambda ids: episodes[chain.slot_of(ids)])


@state_class
class RBFScratch:
    """The rbf step's per-chain state: the radius index, ``ep`` (time id -> time id of its episode's start)
    and ``ring`` (the last ``horizon`` direct matches: (ids, k) of steps t - horizon + 1 .. t)."""

    def __init__(self, index: RadiusIndex):
        self.index = index
        self.ep = np.zeros(1024, dtype=np.int64)
        self.ring: list = []

    def nbytes(self) -> int:
        """Bytes of the index's block copy and the episode-start table."""
        return self.index.nbytes() + self.ep.nbytes

    def __getstate__(self) -> dict:
        # Compact for state files: the episode-start table is zeros past its last written entry.
        # (The radius index keeps its block of points: it cannot re-read ids evicted since its build.)
        ep = self.ep
        nonzero = np.flatnonzero(ep)
        written = int(nonzero[-1]) + 1 if nonzero.shape[0] else 0
        head = ep[:written]
        if written:  # in the smallest integer dtype that holds it
            head = head.astype(np.result_type(np.min_scalar_type(int(head.min())), np.min_scalar_type(int(head.max()))))
        return {**self.__dict__, "ep": {"size": ep.shape[0], "head": head}}

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        packed = state["ep"]
        if isinstance(packed, dict):
            self.ep = np.zeros(int(packed["size"]), dtype=np.int64)
            self.ep[: packed["head"].shape[0]] = packed["head"]


class HammingMetric(KernelMetric):
    """Normalised Hamming similarity (fraction of equal features) times an action-equality factor."""

    def __init__(self, decay: float = 0.5, match_action: bool = True, include_current: bool = True):
        self.decay = decay
        self.match_action = match_action
        self.include_current = include_current

    def kernel(self, chain, cand_feats, cand_actions, slot, t=None):
        return self.anchor_kernel(chain, cand_feats, cand_actions, chain.features_buf[slot], chain.actions_buf[slot], t)

    def anchor_kernel(self, chain, cand_feats, cand_actions, features, action, t=None):
        k = (cand_feats == features).mean(axis=1)
        if self.match_action:
            k *= cand_actions == action
        return k

    def pair_kernel(self, chain, si, st, t_ids=None):
        k = (chain.features_buf[si] == chain.features_buf[st]).mean(axis=1)
        if self.match_action:
            k *= chain.actions_buf[si] == chain.actions_buf[st]
        return k
