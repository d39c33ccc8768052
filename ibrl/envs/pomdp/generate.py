"""Random sparse POMDPs of any size, for benchmarks and tests.

:func:`random_sparse_model` builds a :class:`POMDPModel` directly in sparse
form: each transition row has a random number of nonzeros, each observation
row a fixed number, and the rewards are a mix of every kind of ``R:`` rule
the format has (a step cost for everything, goal states, ``(a, s)``
rewards, single ``(a, s, s', o)`` entries and rows over the observations),
so that no dense array of the rewards is small.  Write it with
:func:`~ibrl.envs.pomdp.writer.write_pomdp`.
"""

from __future__ import annotations

import numpy as np

from ibrl.envs.pomdp.model import POMDPModel
from ibrl.envs.pomdp.rewards import RewardRules
from ibrl.envs.pomdp.sparse import SparseRows

__all__ = ["random_sparse_model"]


def _random_rows(rng, n_rows: int, width: int, lo: int, hi: int):
    counts = rng.integers(lo, hi + 1, size=n_rows)
    idx, val = [], []
    for k in counts.tolist():
        cols = np.sort(rng.choice(width, size=k, replace=False))
        p = rng.random(k) + 0.05
        idx.append(cols)
        val.append(p / p.sum())
    indptr = np.zeros(n_rows + 1, dtype=np.int64)
    np.cumsum(counts, out=indptr[1:])
    return indptr, np.concatenate(idx), np.concatenate(val)


def random_sparse_model(
    n_states: int = 1000,
    n_actions: int = 5,
    n_observations: int = 30,
    *,
    seed: int = 0,
    t_nonzeros: tuple[int, int] = (10, 50),
    o_nonzeros: int = 10,
    discount: float = 0.95,
) -> POMDPModel:
    """A random POMDP with ``t_nonzeros = (lo, hi)`` nonzeros per transition row, ``o_nonzeros`` per observation row.

    Deterministic in ``seed``.  Rewards (in order, later rules override):
    ``-1`` everywhere; ``+10`` for landing in each of ``max(1, S // 100)``
    goal states; a value for 10 % of the ``(a, s)`` pairs; ``2 * S`` single
    ``(a, s, s', o)`` entries on reachable transitions; ``S // 10`` rows over
    the observations.  Start: uniform over the first ``max(1, S // 10)`` states.
    """
    S, A, Z = int(n_states), int(n_actions), int(n_observations)
    lo, hi = (min(x, S) for x in t_nonzeros)
    rng = np.random.default_rng(seed)
    T = SparseRows((A, S, S), *_random_rows(rng, A * S, S, lo, hi))
    k = min(int(o_nonzeros), Z)
    O = SparseRows((A, S, Z), *_random_rows(rng, A * S, Z, k, k))  # noqa: E741

    patterns: list[tuple[int, int, int, int]] = [(-1, -1, -1, -1)]
    blocks: list[np.ndarray] = [np.array([[-1.0]])]
    for g in rng.choice(S, size=max(1, S // 100), replace=False).tolist():
        patterns.append((-1, -1, g, -1))
        blocks.append(np.array([[10.0]]))
    pairs = rng.choice(A * S, size=max(1, A * S // 10), replace=False)
    for r, v in zip(pairs.tolist(), np.round(rng.uniform(-5, 5, pairs.size), 3).tolist()):
        patterns.append((r // S, r % S, -1, -1))
        blocks.append(np.array([[v]]))
    entries = rng.integers(0, T.nnz, size=2 * S)  # reachable (a, s, s') ...
    row_of = np.searchsorted(T.indptr, entries, side="right") - 1
    for e, r in zip(entries.tolist(), row_of.tolist()):
        a, s = divmod(r, S)
        s2 = int(T.indices[e])
        o_idx, _ = O.row(a, s2)  # ... and an observation possible there
        patterns.append((a, s, s2, int(rng.choice(o_idx))))
        blocks.append(np.array([[round(float(rng.uniform(-20, 20)), 3)]]))
    for r in rng.integers(0, A * S, size=max(1, S // 10)).tolist():
        a, s = divmod(r, S)
        patterns.append((a, s, int(rng.integers(S)), -1))
        blocks.append(np.round(rng.uniform(-3, 3, (1, Z)), 3))

    start = np.zeros(S)
    start[: max(1, S // 10)] = 1.0 / max(1, S // 10)
    return POMDPModel(T=T, O=O, R=RewardRules((A, S, S, Z), patterns, blocks), start=start, discount=discount)
