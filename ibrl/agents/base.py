"""What every agent shares: spaces, seeding, the executed-action check, train/eval switches, predict, save/load."""

from __future__ import annotations

import copy
from typing import Any

import numpy as np

from ibrl.core.chain import check_action, check_reward
from ibrl.core.encoders import make_encoder
from ibrl.core.errors import ConfigError, InvalidInstanceError
from ibrl.core.params import Params
from ibrl.core.persistence import load_state, save_state

#: The ``kind`` of an agent file (:meth:`BaseAgent.save`); the bytes are :mod:`ibrl.core.persistence`'s container.
AGENT_KIND = "ibrl-agent"


def save_agent(agent: Any, path) -> None:
    """Write ``agent`` to ``path`` atomically, as an ``ibrl-agent`` file (JSON + arrays, :mod:`ibrl.core.state_io`).

    Raises
    ------
    StateError
        Naming the attribute, if the agent holds something a state file cannot
        (a foreign object, a class outside the allow-list); nothing is written.
    """
    import ibrl

    save_state(path, agent, kind=AGENT_KIND, root="agent",
               meta={"class": f"{type(agent).__module__}.{type(agent).__qualname__}",
                     "ibrl_version": ibrl.__version__})


def load_agent_file(path) -> Any:
    """The agent saved at ``path`` by :func:`save_agent`; loading never runs code from the file.

    Raises
    ------
    ChainFormatError
        Naming the file, if it is missing, truncated, corrupted, not an agent
        file, written by an older ibrl (a pickle, refused), or names a class
        outside the allow-list of :mod:`ibrl.core.state_io`.
    """
    agent, _meta = load_state(path, kind=AGENT_KIND)
    return agent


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
    non-learning copy for evaluation, leaving this agent untouched;
    :meth:`predict` asks such a copy for one action; :meth:`save` and
    :meth:`load` write and read the whole agent (its memory included).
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

    def predict(self, obs: Any, info: dict | None = None) -> int:
        """The greedy action at ``obs``, from a frozen copy: this agent's state does not change.

        Inside an episode (after :meth:`begin_episode`) ``obs`` is taken as
        the next observation after the agent's last proposal was executed
        with reward 0, so a history-based agent matches it against its
        current history; outside one it starts a fresh episode at ``obs``.
        Each call copies the agent (O(memory size)): to roll a policy out,
        use :func:`ibrl.evaluate`, or step one :meth:`frozen_copy`.

        Raises
        ------
        ObservationError
            If ``obs`` is not in the agent's observation space.
        """
        clone = self.frozen_copy()
        if clone._proposed is None:
            return int(clone.begin_episode(obs, info=info))
        return int(clone.step(obs, 0.0, False, False, None, info=info))

    def save(self, path) -> None:
        """Write the agent to ``path`` atomically (an ``ibrl-agent`` file: JSON + arrays, safe to load)."""
        save_agent(self, path)

    @classmethod
    def load(cls, path):
        """The agent saved at ``path``; raises ChainFormatError naming the file, TypeError if it is not a ``cls``."""
        agent = load_agent_file(path)
        if not isinstance(agent, cls):
            raise TypeError(f"{path}: holds a {type(agent).__name__}, not a {cls.__name__}")
        return agent
