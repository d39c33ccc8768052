"""Episodic control on the chain: each instance's own value becomes the return that followed it.

The one-step rules (:mod:`ibrl.agents.updates`) move the *neighbours* of
``s_{t-1}`` towards ``r_t + γ max_a Q(s_t, a)``: a reward travels back one
neighbourhood per visit.  The chain already holds what happened after every
instance, so the rules here write, for each instance ``i`` of an episode
with next action ``a = a_{i+1}``, the return observed from it::

    G_i = r_{i+1} + γ r_{i+2} + ... + γ^{n-1} r_{i+n} + γ^n max_b Q(s_{i+n}, b)
    Q[i, a] += α (G_i − Q[i, a])

* ``nstep`` (:class:`NStepReturnUpdate`, ``n >= 1``): written ``n`` steps
  later, bootstrapping from the estimate ``Q(s_{i+n})`` the agent made then
  (the ``q_now`` it passed); the tail of an episode gets the shorter sums;
* ``mc`` (:class:`MonteCarloUpdate`, ``n = 0``): written when the episode
  ends, the discounted sum of every reward to its end (MFEC's return).

A terminal step bootstraps from 0; an episode cut short (a time limit,
``end_episode`` without a terminal step) bootstraps its pending sums from
the last estimate: truncation is not termination, the task went on.

What a bootstrap reads (``bootstrap``): ``max_b Q(s, b)`` is the policy's
view, and an action without neighbours is valued there by the estimator's
``fallback``, an optimism for choosing actions (100 in the ``kernel``
preset), not an estimate of a return.  Bootstrapped into a return, it
would be written as if the task had paid it: on Acrobot-v1 (-1 a step, 0
at the goal, cut at 500 steps) a cut episode's tail would read near +98,
above any return the task pays.  ``"observed"`` (the default) caps the
bootstrap at the largest discounted return the rewards the chain holds
could pay (``r_max``: the largest reward of a held transition): ``r_max /
(1 - γ)`` when ``r_max >= 0``, and ``r_max`` itself when every reward is
negative (one step, then the episode ends: on Acrobot, before the goal was
ever reached, -1, not the -100 of never ending); no cap at ``γ = 1`` or
before any transition.  It is a function of
the chain alone, so a fresh rule on the same chain reads the same cap;
``"estimate"`` bootstraps from ``max_b Q(s, b)`` as it is (the rule
before the cap).

Memory: the pending transitions of the running episode (at most ``n``,
or the episode for ``mc``), held by the rule's bound state on the chain
(``rule.bind(chain)``, a :class:`ReturnState`; the rule is its
parameters, see :class:`ibrl.agents.updates_chain.EpisodicUpdate`).  A second ``update`` for the same newest
instance (a reflex-vetoed proposal, :meth:`InstanceAgent.learn_from_suppressed`)
writes its reward as the return of the vetoed action at once.  Instances
evicted from a chain with a ``capacity`` are skipped.
"""

from __future__ import annotations

import numpy as np

from ibrl.agents.updates import _check_gamma, _check_rate
from ibrl.agents.updates_chain import EpisodeState, EpisodicUpdate
from ibrl.core.errors import ConfigError
from ibrl.core.protocols import Neighbourhood
from ibrl.core.registry import UPDATES
from ibrl.core.state_io import state_class


#: what a bootstrapped return reads (NStepReturnUpdate's ``bootstrap``)
BOOTSTRAPS = ("observed", "estimate")


def return_bound(chain, gamma: float) -> float:
    """The most a return could be, given the chain's held rewards: ``r_max / (1 - gamma)``, or ``r_max`` if negative.

    ``r_max`` is the largest reward of a held transition (an episode's first
    instance has none); inf if there is none.  A return is at least one
    reward and may end after it, so with only negative rewards the bound is
    ``r_max``, not ``r_max / (1 - gamma)`` (which is the *least* such rewards pay).
    """
    used = min(chain.end, chain.physical_size)
    reached = chain.actions_buf[:used] >= 0  # an episode's first instance (action -1) carries no reward
    if not reached.any():
        return float("inf")
    r_max = float(chain.rewards_buf[:used][reached].max())
    return r_max / (1.0 - gamma) if r_max >= 0 else r_max


@state_class
class ReturnState(EpisodeState):
    """:class:`NStepReturnUpdate`'s memory on a chain: the transitions awaiting their return and the newest bootstrap.

    ``transitions``: ``(time id, next action, reward after it)``, oldest
    first; ``bootstrap``: what the newest instance's return is cut at
    (``max_a Q`` as the rule's ``bootstrap`` reads it, 0 after a terminal step).
    """

    def clear(self) -> None:
        self.transitions: list[tuple[int, int, float]] = []
        self.bootstrap = 0.0

    def pending(self) -> int:
        """Transitions of the running episode whose return is not written yet."""
        return len(self.transitions)


class NStepReturnUpdate(EpisodicUpdate):
    """``Q[i, a_{i+1}] += α (G_i^{(n)} − Q[i, a_{i+1}])`` for every instance ``i`` (see the module docstring).

    ``n``: an int >= 0 (0: Monte-Carlo, the return to the episode's end);
    ``gamma`` in [0, 1]; ``alpha`` in (0, 1]; ``bootstrap`` one of
    :data:`BOOTSTRAPS` (see the module docstring).  ConfigError from ``validate()``.
    """

    state_type = ReturnState
    _LEGACY_MEMORY = {"_pending": "transitions", "_bootstrap": "bootstrap"}
    #: a rule loaded from a state file written before ``bootstrap`` existed goes on with the rule it ran
    bootstrap = "estimate"

    def __init__(self, n: int = 10, gamma: float = 0.99, alpha: float = 1.0, bootstrap: str = "observed"):
        self.n = n
        self.gamma = gamma
        self.alpha = alpha
        self.bootstrap = bootstrap

    def validate(self) -> None:
        if isinstance(self.n, bool) or not isinstance(self.n, (int, np.integer)) or self.n < 0:
            raise ConfigError(f"{type(self).__name__}: n must be an integer >= 0 (0: Monte-Carlo), got {self.n!r}")
        _check_gamma(self.gamma)
        _check_rate("alpha", self.alpha)
        if self.bootstrap not in BOOTSTRAPS:
            raise ConfigError(f"{type(self).__name__}: bootstrap must be one of {', '.join(map(repr, BOOTSTRAPS))}, "
                              f"got {self.bootstrap!r}")

    def bootstrap_value(self, chain, q_now: np.ndarray) -> float:
        """What a return cut at an instance with estimate ``q_now`` bootstraps from (see ``bootstrap``)."""
        value = max(q_now.tolist())
        if self.bootstrap == "observed" and float(self.gamma) < 1.0:
            value = min(value, return_bound(chain, float(self.gamma)))
        return value

    def _write(self, chain, t: int, action: int, target: float) -> None:
        if chain.held(t):
            slot = chain.slot_of(t)
            q = float(chain.q_buf[slot, action])
            chain.q_buf[slot, action] = q + float(self.alpha) * (target - q)

    def learn(self, state: ReturnState, new_step: bool, previous: Neighbourhood, action: int, reward: float,
              q_now: np.ndarray, terminal: bool) -> None:
        chain = state.chain
        before = chain.newest - 1
        if not new_step:  # a vetoed proposal: it ended there with this reward
            self._write(chain, before, int(action), float(reward))
            return
        pending = state.transitions
        pending.append((before, int(action), float(reward)))
        state.bootstrap = 0.0 if terminal else self.bootstrap_value(chain, q_now)
        if terminal:
            self._flush(state)
        elif self.n and len(pending) == self.n:
            gamma, ret = float(self.gamma), state.bootstrap
            for _, _, r in reversed(pending):
                ret = r + gamma * ret
            t, a, _ = pending.pop(0)
            self._write(chain, t, a, ret)

    def _flush(self, state: ReturnState) -> None:
        """Write every pending transition's return, bootstrapped from the newest estimate (0 after a terminal step)."""
        gamma, ret = float(self.gamma), state.bootstrap
        for t, a, r in reversed(state.transitions):
            ret = r + gamma * ret
            self._write(state.chain, t, a, ret)
        state.transitions = []

    def finish(self, state: ReturnState) -> None:
        """Write the pending returns (a cut-off episode bootstraps from its last estimate); the state then forgets the episode."""
        if state.transitions:
            self._flush(state)


class MonteCarloUpdate(NStepReturnUpdate):
    """:class:`NStepReturnUpdate` with ``n = 0``: every return is summed to the episode's end (MFEC's)."""

    def __init__(self, n: int = 0, gamma: float = 0.99, alpha: float = 1.0, bootstrap: str = "observed"):
        self.n = n
        self.gamma = gamma
        self.alpha = alpha
        self.bootstrap = bootstrap


UPDATES.register("nstep", NStepReturnUpdate)
UPDATES.register("mc", MonteCarloUpdate)

__all__ = ["ReturnState", "NStepReturnUpdate", "MonteCarloUpdate"]
