"""Gymnasium wrappers that give any env the one action space ibrl's agents take: ``Discrete(n)``.

* :class:`FlattenMultiDiscreteAction`: a ``MultiDiscrete(nvec)`` action
  becomes ``Discrete(prod(nvec))``, the index of the action vector in
  row-major (C) order, as ``numpy.ravel_multi_index`` numbers it: action
  ``(r, c)`` of a ``MultiDiscrete([8, 8])`` board is ``8 * r + c``.
  :meth:`~FlattenMultiDiscreteAction.action` and
  :meth:`~FlattenMultiDiscreteAction.reverse_action` are inverse
  bijections; a ``start`` offset of the space is kept.
* :class:`DiscretizeBoxAction`: a one-dimensional ``Box(low, high)``
  action (POPGym's pendulum torque) becomes ``Discrete(levels)``, level
  ``k`` the value ``low + k * (high - low) / (levels - 1)``; the ends are
  the bounds, and an odd ``levels`` includes the midpoint (zero torque).
* :func:`discrete_actions` picks the one a space needs (none for a
  ``Discrete`` space) and says what it cannot convert.

These wrappers change the action only: observations, rewards, episode ends
and ``info`` are the wrapped env's.

* :class:`ActionRepeat` changes time instead: each action is played for
  ``repeat`` env steps (an agent's decision lasts that long), the rewards
  summed: the frame skip of DQN and MFEC on Atari.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ibrl.core.errors import ConfigError, InvalidActionError

__all__ = ["FlattenMultiDiscreteAction", "DiscretizeBoxAction", "ActionRepeat", "discrete_actions"]


def _check_index(action: Any, n: int, where: str) -> int:
    if isinstance(action, (bool, np.bool_)) or not isinstance(action, (int, np.integer)) or not 0 <= action < n:
        raise InvalidActionError(f"{where}: action {action!r} is not an integer in 0 .. {n - 1}")
    return int(action)


class FlattenMultiDiscreteAction(gym.ActionWrapper):
    """``MultiDiscrete(nvec, start)`` actions as ``Discrete(prod(nvec))``, in row-major order.

    ``action(i)`` is the vector the wrapped env receives (an int64 array of
    ``nvec``'s shape, ``start`` added); ``reverse_action(vec)`` its index.

    Raises
    ------
    ConfigError
        If the env's action space is not a ``MultiDiscrete``.
    InvalidActionError
        From ``step``/``action``, if the action is not an integer index in range.
    """

    def __init__(self, env: gym.Env):
        super().__init__(env)
        space = env.action_space
        if not isinstance(space, spaces.MultiDiscrete):
            raise ConfigError(f"FlattenMultiDiscreteAction needs a MultiDiscrete action space, got {space}")
        self.nvec = np.asarray(space.nvec, dtype=np.int64)
        self.start = np.asarray(space.start, dtype=np.int64)
        self.action_space = spaces.Discrete(int(np.prod(self.nvec)))

    def action(self, action: Any) -> np.ndarray:
        """The ``MultiDiscrete`` vector of flat index ``action``."""
        index = _check_index(action, int(self.action_space.n), type(self).__name__)
        codes = np.asarray(np.unravel_index(index, tuple(self.nvec.ravel())), dtype=np.int64)
        return codes.reshape(self.nvec.shape) + self.start

    def reverse_action(self, action: Any) -> int:
        """The flat index of the ``MultiDiscrete`` vector ``action``."""
        codes = np.asarray(action, dtype=np.int64).reshape(self.nvec.shape) - self.start
        if (codes < 0).any() or (codes >= self.nvec).any():
            raise InvalidActionError(f"{type(self).__name__}: {action!r} is not in {self.env.action_space}")
        return int(np.ravel_multi_index(tuple(codes.ravel()), tuple(self.nvec.ravel())))


class DiscretizeBoxAction(gym.ActionWrapper):
    """A one-dimensional ``Box`` action as ``Discrete(levels)``: evenly spaced values from ``low`` to ``high``.

    Parameters
    ----------
    env:
        An env whose action space is a ``Box`` of one element (shape ``()``
        or ``(1,)``) with finite bounds.
    levels:
        Number of actions, >= 2.

    Raises
    ------
    ConfigError
        If the space is not such a ``Box`` or ``levels`` is not an int >= 2.
    InvalidActionError
        From ``step``/``action``, if the action is not an integer index in range.
    """

    def __init__(self, env: gym.Env, levels: int):
        super().__init__(env)
        space = env.action_space
        if not isinstance(space, spaces.Box) or int(np.prod(space.shape)) != 1:
            raise ConfigError(f"DiscretizeBoxAction needs a Box action space of one element, got {space}")
        low, high = float(np.ravel(space.low)[0]), float(np.ravel(space.high)[0])
        if not (np.isfinite(low) and np.isfinite(high)):
            raise ConfigError(f"DiscretizeBoxAction needs finite bounds, got {space}")
        if isinstance(levels, bool) or not isinstance(levels, (int, np.integer)) or levels < 2:
            raise ConfigError(f"action_levels must be an int >= 2, got {levels!r}")
        self.values = np.linspace(low, high, int(levels)).astype(space.dtype)
        self._shape = space.shape
        self.action_space = spaces.Discrete(int(levels))

    def action(self, action: Any) -> np.ndarray:
        """The ``Box`` value of level ``action``, in the wrapped space's shape and dtype."""
        index = _check_index(action, int(self.action_space.n), type(self).__name__)
        return np.full(self._shape, self.values[index], dtype=self.values.dtype)


class ActionRepeat(gym.Wrapper):
    """Each action played for ``repeat`` env steps, or until the episode ends: one step of this env.

    A step returns the last observation, the sum of the rewards, the last
    step's ``terminated``/``truncated`` and ``info``, in which each flag the
    env declares a run counts (``metadata["info_counters"]``: the Khepera's
    ``collision``) is true if it was on any of the steps.  A time limit of the
    wrapped env (its ``TimeLimit``) still counts env steps, so an episode
    cut at 500 env steps lasts ``ceil(500 / repeat)`` steps here, and its
    return is the same sum of rewards as without the wrapper.  Why: on tasks
    that pay for pumping energy (Acrobot-v1) a greedy policy that switches
    action every step can chatter in place (it did, for windowed MFEC, see
    the continuous results page); a decision that lasts several steps cannot.

    Raises
    ------
    ConfigError
        If ``repeat`` is not an integer >= 1.
    """

    def __init__(self, env: gym.Env, repeat: int):
        super().__init__(env)
        self.repeat = self.check(repeat)
        self._flags = tuple(((env.metadata or {}).get("info_counters") or {}).values())  # the info keys a run counts

    @staticmethod
    def check(repeat: Any) -> int:
        """``repeat`` as an int, or ConfigError if it is not an integer >= 1."""
        if isinstance(repeat, bool) or not isinstance(repeat, (int, np.integer)) or repeat < 1:
            raise ConfigError(f"action_repeat must be an integer >= 1, got {repeat!r}")
        return int(repeat)

    def step(self, action: Any):
        total, flagged = 0.0, set()
        for _ in range(self.repeat):
            obs, reward, terminated, truncated, info = self.env.step(action)
            total += float(reward)
            flagged.update(key for key in self._flags if info.get(key))
            if terminated or truncated:
                break
        if flagged:  # a counted event on an earlier step is not lost with that step's info
            info = {**info, **{key: True for key in flagged}}
        return obs, total, terminated, truncated, info


def discrete_actions(env: gym.Env, box_levels: int | None = None) -> gym.Env:
    """``env`` with a ``Discrete`` action space: as it is, flattened (``MultiDiscrete``) or discretised (``Box``).

    ``box_levels`` is :class:`DiscretizeBoxAction`'s ``levels``, needed only
    for a ``Box`` action space.

    Raises
    ------
    ConfigError
        If a ``Box`` action space is given no ``box_levels``, or the action
        space is of a kind no wrapper here converts (``Tuple``, ``Dict``,
        ``MultiBinary``, a ``Box`` of several elements).
    """
    space = env.action_space
    if isinstance(space, spaces.Discrete):
        return env
    if isinstance(space, spaces.MultiDiscrete):
        return FlattenMultiDiscreteAction(env)
    if isinstance(space, spaces.Box) and int(np.prod(space.shape)) == 1:
        if box_levels is None:
            raise ConfigError(f"the action space {space} is continuous: give a number of action levels to discretise it")
        return DiscretizeBoxAction(env, box_levels)
    raise ConfigError(f"cannot turn the action space {space} into a Discrete one "
                      "(Discrete, MultiDiscrete and one-element Box spaces are supported)")
