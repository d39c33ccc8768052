"""Kernel history metrics: a soft ``cond`` with geometric decay.

    d_t[i] = k(s_i, s_t) + decay * d_{t-1}[i-1]      (carry 0 across episode starts)

with ``k`` in [0, 1].  Every stored instance gets a score, so a step is a
dense O(N) pass; these are the natural metrics for continuous observations
(``rbf``) and for discrete ones where partial agreement should count
(``hamming``).  ``decay`` in [0, 1) bounds the scores by ``1 / (1 - decay)``.
"""

from __future__ import annotations

import abc
import math

import numpy as np

from ibrl.core.errors import ConfigError
from ibrl.metrics.base import _EMPTY_IDS, _EMPTY_VALS, HistoryMetric, _check_flag, _is_number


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
    def kernel(self, chain, cand_feats: np.ndarray, cand_actions: np.ndarray, slot: int) -> np.ndarray:
        """``k(i, t)`` in [0, 1] for candidate rows (features ``(m, n_features)``, actions ``(m,)``) against ``slot``; float64 ``(m,)``."""

    def pair_kernel(self, chain, si: np.ndarray, st: np.ndarray) -> np.ndarray:
        """``k`` for each pair of slots ``(si[j], st[j])``: float64 ``(len(si),)``; override with a vectorised form."""
        return np.array([self.kernel(chain, chain.features_buf[a : a + 1], chain.actions_buf[a : a + 1], b)[0] for a, b in zip(si, st)])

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
        vals = self.kernel(chain, feats, actions, s_t)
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
        scale = 1.0
        while ids.shape[0] and scale > 0.0:
            si, st = chain.slot_of(ids), chain.slot_of(anchor)
            a_i, a_t = chain.actions_buf[si], chain.actions_buf[st]
            diff_k = self.pair_kernel(chain, si, st)
            out[out_idx] += scale * diff_k
            alive = (a_i != -1) & (a_t != -1) & (ids - 1 >= chain.start)
            ids, anchor, out_idx = ids[alive] - 1, anchor[alive] - 1, out_idx[alive]
            scale *= self.decay
        return out

    def reference_score(self, chain, i: int, t: int) -> float:
        total, scale = 0.0, 1.0
        while i >= chain.start:
            si, st = chain.slot_of(i), chain.slot_of(t)
            k = self.kernel(chain, chain.features_buf[si : si + 1], chain.actions_buf[si : si + 1], st)
            total += scale * float(k[0])
            if chain.actions_buf[si] == -1 or chain.actions_buf[st] == -1:
                break
            scale *= self.decay
            if scale == 0.0:
                break
            i, t = i - 1, t - 1
        return total


class RBFMetric(KernelMetric):
    """Gaussian kernel on the features times an action-equality factor.

    ``k(i, t) = exp(-||o_i - o_t||^2 / (2 bandwidth^2)) * [a_i == a_t]``
    (the factor is dropped when ``match_action=False``).  ``bandwidth`` is in
    the units of the encoded features (level codes for discrete spaces, raw
    readings for continuous ones) and must be > 0; ``decay`` in [0, 1).
    Invalid values raise ConfigError at construction.
    """

    def __init__(self, bandwidth: float = 1.0, decay: float = 0.5, match_action: bool = True, include_current: bool = True):
        self.bandwidth = bandwidth
        self.decay = decay
        self.match_action = match_action
        self.include_current = include_current

    def validate(self) -> None:
        super().validate()
        if not (_is_number(self.bandwidth) and self.bandwidth > 0 and math.isfinite(self.bandwidth)):
            raise ConfigError(f"rbf: bandwidth must be a positive number, got {self.bandwidth!r}")

    def kernel(self, chain, cand_feats, cand_actions, slot):
        diff = cand_feats.astype(np.float64, copy=False) - chain.features_buf[slot].astype(np.float64)
        k = np.exp(np.einsum("ij,ij->i", diff, diff) * (-0.5 / float(self.bandwidth) ** 2))
        if self.match_action:
            k *= cand_actions == chain.actions_buf[slot]
        return k

    def pair_kernel(self, chain, si, st):
        diff = chain.features_buf[si].astype(np.float64) - chain.features_buf[st].astype(np.float64)
        k = np.exp(np.einsum("ij,ij->i", diff, diff) * (-0.5 / float(self.bandwidth) ** 2))
        if self.match_action:
            k *= chain.actions_buf[si] == chain.actions_buf[st]
        return k


class HammingMetric(KernelMetric):
    """Normalised Hamming similarity (fraction of equal features) times an action-equality factor."""

    def __init__(self, decay: float = 0.5, match_action: bool = True, include_current: bool = True):
        self.decay = decay
        self.match_action = match_action
        self.include_current = include_current

    def kernel(self, chain, cand_feats, cand_actions, slot):
        k = (cand_feats == chain.features_buf[slot]).mean(axis=1)
        if self.match_action:
            k *= cand_actions == chain.actions_buf[slot]
        return k

    def pair_kernel(self, chain, si, st):
        k = (chain.features_buf[si] == chain.features_buf[st]).mean(axis=1)
        if self.match_action:
            k *= chain.actions_buf[si] == chain.actions_buf[st]
        return k
