"""What every agent shares: spaces, seeding, the executed-action check, train/eval switches."""

from __future__ import annotations

import copy
from typing import Any

import numpy as np

from ibrl.core.chain import check_action, check_reward
from ibrl.core.encoders import make_encoder
from ibrl.core.errors import ConfigError, InvalidInstanceError
from ibrl.core.params import Params


def n_actions_of(action_space: Any) -> int:
    """Number of actions of a ``Discrete`` space (or an int)."""
    if isinstance(action_space, (int, np.integer)):
        n = int(action_space)
    elif type(action_space).__name__ == "Discrete":
        if int(getattr(action_space, "start", 0)) != 0:
            raise ConfigError(f"ibrl agents need Discrete action spaces starting at 0, got {action_space}")
        n = int(action_space.n)
    else:
        raise ConfigError(f"ibrl agents act in Discrete action spaces, got {action_space!r}")
    if n < 1:
        raise ConfigError(f"action space must have at least one action, got {n}")
    return n


class BaseAgent(Params):
    """Common plumbing; subclasses implement ``_begin(features)`` and ``_step(...)``.

    ``greedy=True`` turns exploration off, ``learning=False`` turns
    updates off; :meth:`frozen_copy` returns an independent greedy,
    non-learning copy for evaluation, leaving this agent untouched.
    """

    greedy: bool = False
    learning: bool = True

    def _setup(self, observation_space, action_space, seed, obs_bins=None, obs_bins_warmup=None, obs_scale=None):
        # obs_bins: cut Box features into levels; obs_scale: common units (ibrl.core.encoders)
        self.n_actions = n_actions_of(action_space)
        self.encoder = make_encoder(observation_space, obs_bins=obs_bins, obs_bins_warmup=obs_bins_warmup,
                                    obs_scale=obs_scale)
        self._proposed: int | None = None
        self._seed = seed
        self.greedy = False
        self.learning = True

    def _check_executed(self, executed_action) -> int:
        if executed_action is None:
            if self._proposed is None:
                raise InvalidInstanceError(f"{type(self).__name__}.step: no episode is running; call begin_episode first")
            return self._proposed
        return check_action(executed_action, self.n_actions, "executed_action")

    @staticmethod
    def _check_reward(reward) -> float:
        return check_reward(reward)

    def frozen_copy(self):
        """An independent copy that acts greedily and does not learn (for evaluation)."""
        clone = copy.deepcopy(self)
        clone.greedy = True
        clone.learning = False
        return clone
