"""Compiled per-step arithmetic of the update rules and estimators (numba).

Each kernel is the exact twin of a numpy/Python path in
:mod:`ibrl.agents.updates` or :mod:`ibrl.agents.estimators`: the same
floating-point operations in the same order, so results are bit-identical
(the tests compare both).  They pay off because a step touches only the
K neighbours of each action: a dozen numpy calls on 8-element arrays cost
far more than the arithmetic.  :data:`ENABLED` says whether the rules use
them: False until :data:`KERNELS` has compiled them (in a background thread
that an :class:`~ibrl.agents.InstanceAgent` starts when it is built; the
numpy twins answer meanwhile), never with ``IBRL_NO_NUMBA=1``; tests switch
it to run both.

Slots: ``capacity`` is the chain's capacity, 0 for an unbounded chain
(slot = time id); otherwise slot = time id % capacity.
"""

from __future__ import annotations

import numpy as np

from ibrl.core.compiled import Warmup, jit

#: Whether :mod:`ibrl.agents.updates` and :mod:`ibrl.agents.estimators` call these kernels (set by :data:`KERNELS`).
ENABLED = False


@jit
def _row_max(q, s):
    """``max(q[s])`` as Python's ``max`` returns it: the first of the largest (no NaN in a chain)."""
    best = q[s, 0]
    for b in range(1, q.shape[1]):
        if q[s, b] > best:
            best = q[s, b]
    return best


@jit
def nsm_update(q, rewards, terminal, ids, capacity, action, beta, gamma):
    """McCallum's rule on the voters ``ids`` for ``action``: all targets read before any voter moves.

    ``q[i, action] = (1 - beta) * q[i, action] + beta * (rewards[i+1] + gamma * (0 if terminal[i+1] else max q[i+1]))``.
    """
    n = ids.shape[0]
    moved = np.empty(n)
    for j in range(n):
        s = ids[j] % capacity if capacity else ids[j]
        u = (ids[j] + 1) % capacity if capacity else ids[j] + 1
        bootstrap = 0.0 if terminal[u] else _row_max(q, u)
        moved[j] = (1.0 - beta) * q[s, action] + beta * (rewards[u] + gamma * bootstrap)
    for j in range(n):
        q[ids[j] % capacity if capacity else ids[j], action] = moved[j]


@jit
def wnnm_update(q, ids, d, capacity, action, q_now, reward, terminal, alpha, gamma, by_sum):
    """Eq. 2 on the neighbours ``ids`` (distinct) for ``action``: ``q += (target - q) * (d * coef)``.

    ``target = reward`` (terminal) or ``reward + gamma * max(q_now)``; ``coef = alpha / sum(d)`` (``by_sum``,
    summed in order) or ``alpha / max(d)``.
    """
    n = ids.shape[0]
    if by_sum:
        total = 0.0
        for j in range(n):
            total += d[j]
        coef = alpha / total
    else:
        top = d[0]
        for j in range(1, n):
            if d[j] > top:
                top = d[j]
        coef = alpha / top
    if terminal:
        target = reward
    else:
        best = q_now[0]
        for b in range(1, q_now.shape[0]):
            if q_now[b] > best:
                best = q_now[b]
        target = reward + gamma * best
    for j in range(n):
        s = ids[j] % capacity if capacity else ids[j]
        current = q[s, action]
        q[s, action] = current + (target - current) * (d[j] * coef)


@jit
def uniform_means(q, ids, bounds, capacity, fallback):
    """Per action ``a``: the mean of ``q[ids[bounds[a]:bounds[a + 1]], a]`` summed in order, ``fallback`` without neighbours."""
    n_actions = len(bounds) - 1
    out = np.empty(n_actions)
    for a in range(n_actions):
        lo, hi = bounds[a], bounds[a + 1]
        if hi == lo:
            out[a] = fallback
            continue
        total = 0.0
        for j in range(lo, hi):
            total += q[ids[j] % capacity if capacity else ids[j], a]
        out[a] = total / (hi - lo)
    return out


def _compile_kernels() -> None:
    """Run each kernel once on small inputs of the types the rules pass (then :data:`ENABLED`)."""
    global ENABLED
    q, rewards, terminal = np.zeros((4, 2)), np.zeros(4), np.zeros(4, dtype=np.bool_)
    ids, d = np.array([0, 1], dtype=np.int64), np.array([1.0, 2.0])
    for capacity in (0, 4):
        nsm_update(q, rewards, terminal, ids, capacity, 0, 0.1, 0.9)
        for by_sum in (False, True):
            wnnm_update(q, ids, d, capacity, 1, np.zeros(2), 0.0, False, 0.2, 0.9, by_sum)
        uniform_means(q, ids, [0, 1, 2], capacity, 0.0)
    ENABLED = True


#: The kernels above, compiled once per process in a background thread (see :class:`ibrl.core.compiled.Warmup`).
KERNELS = Warmup("the agents' per-step kernels", _compile_kernels, announce=True)


__all__ = ["ENABLED", "KERNELS", "nsm_update", "wnnm_update", "uniform_means"]
