"""Directed exploration from what an instance-based agent knows: how familiar each action is here.

An unfamiliar history has few or weak neighbours.  :class:`NoveltyBonus`
adds ``β / sqrt(1 + n(a))`` to each action's value, where ``n(a)`` is the
familiarity of action ``a`` in the current neighbourhood, and explores
ε-greedily on the result.  Greedy evaluation ignores the bonus.

Familiarity per action:

* per-action pools (NSM): ``a``'s own neighbours;
* a global pool (WNNM): the neighbours whose NEXT action was ``a``
  (``chain.actions[i + 1]``) -- what was done from histories like this one.
  A robot that keeps turning left in place builds a history whose
  neighbours all turned left next, so "turn left" becomes familiar fast and
  the bonus shifts to the actions not yet tried there: the candidate remedy
  for the "dance".
"""

from __future__ import annotations

import math

import numpy as np

from ibrl.agents.policies import _SeededPolicy
from ibrl.core.errors import ConfigError
from ibrl.core.protocols import PolicyContext
from ibrl.core.sums import sequential_sum


def action_familiarity(context: PolicyContext, counted: bool = False) -> np.ndarray:
    """``n(a)`` for every action: the summed scores (``counted``: the number) of ``a``'s neighbours.

    For a pooled (global) neighbourhood a neighbour ``i`` counts for the
    action that followed it, ``chain.actions[i + 1]``; one that closed its
    episode (no next action) counts for none.  Returns float64, shape
    ``(chain.n_actions,)``, entries >= 0.
    """
    chain, nb = context.chain, context.neighbourhood
    n_actions = chain.n_actions
    if not nb.pooled:
        if counted:
            return np.array([float(ids.shape[0]) for ids in nb.ids])
        return np.array([sequential_sum(scores.tolist()) for scores in nb.scores])
    ids, scores = nb.ids[0], nb.scores[0]
    if ids.shape[0] == 0:
        return np.zeros(n_actions)
    following = chain.next_actions(ids).astype(np.int64)
    valid = following >= 0  # -1: the neighbour's successor opened a new episode
    weights = None if counted else scores[valid]
    return np.bincount(following[valid], weights=weights, minlength=n_actions).astype(np.float64)


class NoveltyBonus(_SeededPolicy):
    """ε-greedy on ``Q⁺(a) = Q(a) + β / sqrt(1 + n(a))``, ``n(a)`` the familiarity of ``a`` here.

    ``select(q, greedy=True)`` is the greedy action on ``q`` alone (the
    bonus shapes training only); otherwise ``context`` (a
    :class:`ibrl.core.PolicyContext`) is required, ConfigError without it.

    Parameters
    ----------
    beta:
        Bonus scale, a finite float >= 0 (0: plain ε-greedy on ``Q``).  An
        action no neighbour vouches for gets the full ``β``.
    epsilon:
        Probability of a uniformly random action, in [0, 1] (the paper's 0.1
        by default, so the bonus is added to the paper's exploration).
    familiarity:
        ``"score"`` (default): ``n(a)`` sums the similarity scores of ``a``'s
        neighbours (a long, close match counts more than a weak one);
        ``"count"``: their number.  See :func:`action_familiarity`.
    """

    def __init__(self, beta: float = 0.5, epsilon: float = 0.1, familiarity: str = "score"):
        self.beta = beta
        self.epsilon = epsilon
        self.familiarity = familiarity

    def validate(self) -> None:
        if not (math.isfinite(float(self.beta)) and float(self.beta) >= 0.0):
            raise ConfigError(f"novelty policy: beta must be a finite number >= 0, got {self.beta}")
        if not 0.0 <= float(self.epsilon) <= 1.0:
            raise ConfigError(f"novelty policy: epsilon must be in [0, 1], got {self.epsilon}")
        if self.familiarity not in ("score", "count"):
            raise ConfigError(f"novelty policy: familiarity must be 'score' or 'count', got {self.familiarity!r}")

    def bonus(self, context: PolicyContext) -> np.ndarray:
        """``β / sqrt(1 + n(a))`` per action, float64 of shape ``(n_actions,)``."""
        n = action_familiarity(context, counted=self.familiarity == "count")
        return float(self.beta) / np.sqrt(1.0 + n)

    def select(self, q: np.ndarray, greedy: bool = False, context: PolicyContext | None = None) -> int:
        """Greedy on ``q`` if ``greedy``; else ε-random or greedy on ``q`` plus the bonus."""
        if greedy:
            return self.greedy_action(q)
        if self.epsilon and self.rng.random() < self.epsilon:
            return int(self.rng.integers(q.shape[0]))
        if context is None:
            raise ConfigError("novelty policy: select needs the agent's context (chain and neighbourhood); "
                              "use it with an InstanceAgent (agent=wnnm, nsm, kernel or instance)")
        return self.greedy_action(q + self.bonus(context))


__all__ = ["NoveltyBonus", "action_familiarity"]
