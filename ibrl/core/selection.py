"""The ``k`` largest scores of a pool: the selection :class:`~ibrl.agents.TopKSelector` makes, shared with exact shortcuts.

A bound metric state that offers ``top_k(k, pool)``
(:class:`~ibrl.core.protocols.TopKCapable`) must return exactly what the
selector returns on the state's ``sparse_scores``; a state that finds a
*subset* of those scores guaranteed to hold every instance the selection
picks (``window_rbf``'s smaller radius) runs this same function on it.
"""

from __future__ import annotations

import numpy as np

from ibrl.core.protocols import Neighbourhood

_EMPTY_IDS = np.empty(0, dtype=np.int64)
_EMPTY_VALS = np.empty(0, dtype=np.float64)
_PARTITION_ABOVE = 512
_BOUNDS: dict = {}


def top_k(scores: np.ndarray, k: int) -> np.ndarray:
    """Indices of the ``k`` largest ``scores``, ties broken towards the largest index.

    ``scores`` must be ordered by recency (ascending positions), so "largest
    index" means "most recent instance".  Returned indices are ordered by
    ascending (score, index): the best neighbour comes last.  Small inputs
    are sorted (one stable ``argsort``); large ones are partitioned first, O(n).
    """
    n = scores.shape[0]
    if n > _PARTITION_ABOVE and n > k:
        kth = np.partition(scores, n - k)[n - k]  # the k-th largest value
        keep = np.flatnonzero(scores >= kth)
        return keep[np.argsort(scores[keep], kind="stable")[-k:]]
    # a stable sort keeps equal scores in index (= recency) order, so the last k win ties
    return np.argsort(scores, kind="stable")[-k:]


def _bounds(n_actions: int) -> np.ndarray:
    """``np.arange(n_actions + 1)``, made once per action count (the segment starts ``select_top_k`` looks up)."""
    bounds = _BOUNDS.get(n_actions)
    if bounds is None:
        bounds = _BOUNDS[n_actions] = np.arange(n_actions + 1)
    return bounds


def select_top_k(chain, positions: np.ndarray, scores: np.ndarray, k: int, pool: str) -> Neighbourhood:
    """Neighbours of the newest instance from ``sparse_scores`` output: the ``k`` largest scores of ``pool``.

    ``positions`` (int64, ascending, offsets from ``chain.start``) and
    ``scores`` (float64, > 0).  ``pool="global"``: the ``k`` largest
    overall; ``"per_action"``: for each action ``a``, the ``k`` largest
    among the instances whose *next* action was ``a`` (instances that close
    an episode never vote).  Ties go to the most recent.  Returns time ids;
    within each action the neighbours are ordered by ascending (score, recency),
    except a global pool of at most ``k`` candidates: all of them, in recency
    order, unsorted (sorting them would change the order estimators sum in,
    and so committed results in their last bits).
    """
    ids = positions + chain.start if chain.start else positions
    if pool == "global":
        if ids.shape[0] > k:
            chosen = top_k(scores, k)
            ids, scores = ids[chosen], scores[chosen]
        return Neighbourhood.from_flat(ids, scores, [0, ids.shape[0]], True, chain.n_actions)
    n_actions = chain.n_actions
    if ids.shape[0] == 0:
        return Neighbourhood.from_flat(_EMPTY_IDS, _EMPTY_VALS, [0] * (n_actions + 1), False, n_actions)
    nxt = chain.next_actions(ids)  # -1 after the newest instance (a rollout may pick it): in no action's segment
    # One sort by (next action, score), then the last k of each action's segment.  ``positions``
    # ascend and the sort is stable: equal scores stay in recency order, so the last k win ties.
    order = np.lexsort((scores, nxt))
    bounds = np.searchsorted(nxt[order], _bounds(n_actions)).tolist()
    segments, cut = [], [0]
    for a in range(n_actions):
        lo, hi = bounds[a], bounds[a + 1]
        segments.append(order[max(lo, hi - k) : hi])
        cut.append(cut[-1] + segments[-1].shape[0])
    seg = np.concatenate(segments)
    return Neighbourhood.from_flat(ids[seg], scores[seg], cut, False, n_actions)


__all__ = ["select_top_k", "top_k"]
