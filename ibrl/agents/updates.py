"""Update rules: how a transition changes the stored action values ``Q[i, a]``.

* ``wnnm`` (seed, eq. 2): every neighbour ``i`` found at ``t-1`` moves
  towards the *current* target ``r_t + γ max_a Q(s_t, a)``, in proportion
  to its similarity.
* ``nsm`` (McCallum): every voter ``i`` for the executed action moves
  towards *its own* successor, ``r_{i+1} + γ max_a Q[i+1, a]``.
* ``q``: one-step Q-learning on the previous instance alone.

Every rule derives from :class:`UpdateRuleBase`, whose ``end_episode`` hook
does nothing; rules with per-episode state (:mod:`ibrl.agents.updates_chain`)
override it.
"""

from __future__ import annotations

import warnings

import numpy as np

from ibrl.agents import _kernels
from ibrl.core.errors import ConfigError
from ibrl.core.params import Params
from ibrl.core.protocols import Neighbourhood
from ibrl.core.registry import UPDATES
from ibrl.core.sums import sequential_sum


def _check_rate(name: str, value: float) -> None:
    if not (0.0 < float(value) <= 1.0):
        raise ConfigError(f"update: {name} must be in (0, 1], got {value}")


def _check_gamma(value: float) -> None:
    if not (0.0 <= float(value) <= 1.0):
        raise ConfigError(f"update: gamma must be in [0, 1], got {value}")


class UpdateRuleBase(Params):
    """What every update rule shares: the optional episode-end hook of the UpdateRule protocol, a no-op.

    Subclass it for a plugin rule: :class:`ibrl.agents.InstanceAgent` calls
    ``end_episode(chain)`` when an episode ends and refuses (ConfigError) a
    rule that has no such method.
    """

    def end_episode(self, chain) -> None:
        """Nothing to do: this rule keeps no per-episode state."""
        return None


class WNNMUpdate(UpdateRuleBase):
    """``Q[i, a_t] += α ŵ_i (r_t + γ max_a Q(s_t, a) − Q[i, a_t])`` for each neighbour ``i`` of ``s_{t-1}``.

    ``weights`` sets the spreading factor ``ŵ_i`` from the raw scores
    ``d_i``: ``"max"`` (``d_i / max d``, the default: the nearest neighbour
    gets the full rate), ``"sum"`` (``d_i / sum d``: the update's total mass
    is α), or ``"raw"`` (``d_i`` as in the paper; since ``d`` grows with the
    match length, ``α d > 1`` overshoots the target, and a RuntimeWarning
    says so, once per ``alpha`` under Python's default warning filter: the
    rule keeps no flag of its own).  ``alpha`` in (0, 1], ``gamma`` in [0, 1]; ``validate()``
    raises ConfigError otherwise (InstanceAgent calls it at construction).
    """

    def __init__(self, alpha: float = 0.2, gamma: float = 0.9, weights: str = "max"):
        self.alpha = alpha
        self.gamma = gamma
        self.weights = weights

    def validate(self) -> None:
        _check_rate("alpha", self.alpha)
        _check_gamma(self.gamma)
        if self.weights not in ("max", "sum", "raw"):
            raise ConfigError(f"wnnm update: weights must be 'max', 'sum' or 'raw', got {self.weights!r}")

    def spreading_coefficient(self, d: np.ndarray) -> float:
        """The factor ``c`` with ``α ŵ_i = c · d_i`` for the neighbours' scores ``d`` (non-empty, > 0).

        ``α / max d`` (``weights="max"``), ``α / sum d`` (``"sum"``) or ``α``
        (``"raw"``, which warns when ``α · max d > 1`` overshoots).
        """
        listed = d.tolist()  # K is small: Python reductions beat numpy calls
        if self.weights == "max":
            return self.alpha / max(listed)
        if self.weights == "sum":
            return self.alpha / sequential_sum(listed)  # the kernel's order
        if self.alpha * max(listed) > 1.0:
            # one message per alpha, so the default filter shows it once, not every step
            warnings.warn(
                f"wnnm update with weights='raw' and alpha = {self.alpha}: alpha * d > 1 overshoots the "
                "target (raw scores grow with the match length); consider weights='max'",
                RuntimeWarning,
                stacklevel=3,
            )
        return self.alpha

    def update(self, chain, previous: Neighbourhood, action: int, reward: float, q_now: np.ndarray, terminal: bool) -> None:
        ids, d = previous.members(action)
        if ids.shape[0] == 0:
            return
        if _kernels.ENABLED and self.weights != "raw" and type(q_now) is np.ndarray:  # ("raw" may warn: below)
            _kernels.wnnm_update(chain.q_buf, ids, d, chain.capacity or 0, action, q_now, float(reward), bool(terminal),
                                 float(self.alpha), float(self.gamma), self.weights == "sum")
            return
        coef = self.spreading_coefficient(d)
        target = reward if terminal else reward + self.gamma * max(q_now.tolist())
        slots = chain.slot_of(ids)
        column = chain.q_buf[:, action]  # a view: 1-D gathers are much cheaper than 2-D fancy indexing
        current = column[slots]
        # Q += α ŵ (target − Q), with ŵ = d / max d (or / sum d, or raw d)
        column[slots] = current + (target - current) * (d * coef)


class NSMUpdate(UpdateRuleBase):
    """McCallum's rule: each voter ``i`` for the executed action, ``q_i ← (1−β) q_i + β (r_{i+1} + γ U(s_{i+1}))``.

    ``q_i = Q[i, a]`` with ``a`` the executed action (the voter's own next
    action) and ``U(s_{i+1}) = max_a Q[i+1, a]``, 0 if ``i+1`` terminated its
    episode.  ``beta`` in (0, 1], ``gamma`` in [0, 1] (ConfigError from ``validate()``).
    """

    def __init__(self, beta: float = 0.1, gamma: float = 0.9):
        self.beta = beta
        self.gamma = gamma

    def validate(self) -> None:
        _check_rate("beta", self.beta)
        _check_gamma(self.gamma)

    def update(self, chain, previous: Neighbourhood, action: int, reward: float, q_now: np.ndarray, terminal: bool) -> None:
        ids = previous.members(action)[0]
        if ids.shape[0] == 0:
            return
        # Every target is read before any voter moves: voters i and i+1 can both vote for one
        # action, and i's target reads Q[i+1] (the update is simultaneous, not ordered).
        if _kernels.ENABLED:
            _kernels.nsm_update(chain.q_buf, chain.rewards_buf, chain.terminal_buf, ids, chain.capacity or 0, action,
                                self.beta, self.gamma)
            return
        slots = chain.slot_of(ids)
        succ = chain.slot_of(ids + 1)
        bootstrap = np.where(chain.terminal_buf[succ], 0.0, chain.q_buf[succ].max(axis=1))
        target = chain.rewards_buf[succ] + self.gamma * bootstrap
        column = chain.q_buf[:, action]
        column[slots] = (1.0 - self.beta) * column[slots] + self.beta * target



class QUpdate(UpdateRuleBase):
    """One-step Q-learning on the previous instance alone: ``Q[t-1, a_t] += α (r_t + γ max Q(s_t) − Q[t-1, a_t])``."""

    def __init__(self, alpha: float = 0.2, gamma: float = 0.9):
        self.alpha = alpha
        self.gamma = gamma

    def validate(self) -> None:
        _check_rate("alpha", self.alpha)
        _check_gamma(self.gamma)

    def update(self, chain, previous: Neighbourhood, action: int, reward: float, q_now: np.ndarray, terminal: bool) -> None:
        prev = chain.newest - 1
        if prev < chain.start:
            return
        s = chain.slot_of(prev)
        target = reward if terminal else reward + self.gamma * max(q_now.tolist())
        chain.q_buf[s, action] += self.alpha * (target - chain.q_buf[s, action])


UPDATES.register("wnnm", WNNMUpdate)
UPDATES.register("nsm", NSMUpdate)
UPDATES.register("q", QUpdate)


def make_update(name: str, **params):
    """Build the update rule registered as ``name``."""
    return UPDATES.get(name)(**params)


__all__ = ["UpdateRuleBase", "WNNMUpdate", "NSMUpdate", "QUpdate", "make_update"]
