"""Checkpointing an env by replay: how its episode began, and the actions since.

Some envs hold objects a state file cannot (POPGym's card decks and mazes,
bsuite's ``dm_env``, MiniGrid's grid of objects, highway-env's road), so a run checkpoint
cannot store their attributes.  Their state at any step is still a function
of the random generators they draw from when the episode is reset, of
``reset``'s ``seed`` and ``options``, and of the actions taken since: what
gymnasium's seeding contract promises.  :class:`EpisodeRecord` keeps those
(a generator snapshot, two arguments, one action per step), and
:func:`replay_episode` rebuilds the env from them: it restores the
generators, resets and plays the actions again, so the env continues as if
it had never stopped (the Khepera room does the same for its pymunk space).
Generators the env shares with the rest of the process (the global ones a
POPGym Labyrinth draws its mazes from) are also recorded as they are at the
checkpoint and set so after the replay: the replay repeats the env's draws,
not those other code made since the episode began.

Two ways to use it:

* an env class of ibrl's records in its own ``reset`` and ``step`` and
  takes ``get_dynamic_state`` / ``set_dynamic_state`` from
  :class:`ReplayedEpisode`, naming the generators it draws from
  (:class:`ibrl.envs.bsuite.BsuiteMemoryChain`,
  :class:`ibrl.envs.minigrid.MiniGridEgocentric`,
  :class:`ibrl.envs.highway.DiscreteHighwayEnv`);
* an env class of a package's is wrapped in :class:`EpisodeReplay`, which
  records around it (POPGym's tasks, :func:`ibrl.envs.popgym.make_popgym_env`).

A run checkpoint stores a layer that defines ``get_dynamic_state`` and
nothing beneath it (:mod:`ibrl.experiment.checkpoint`): the replay rebuilds
the layers beneath.  The replay checks itself: if the replayed episode does
not end on the observation recorded last, the env is not a function of what
was recorded (it draws from a generator the record does not hold), and
:func:`replay_episode` raises instead of continuing from a different state.
"""

from __future__ import annotations

import copy
from typing import Any, Callable

import gymnasium as gym
import numpy as np

from ibrl.core.errors import ChainFormatError

__all__ = ["EpisodeRecord", "EpisodeReplay", "ReplayedEpisode", "replay_episode", "np_random_of"]


def np_random_of(env: gym.Env) -> np.random.Generator:
    """The generator ``env``'s episodes draw from: its unwrapped env's ``np_random`` (made from entropy if unset)."""
    return env.unwrapped.np_random


def _same(a: Any, b: Any) -> bool:
    """Whether two observations are equal (arrays, numbers, and tuples or dicts of them), bit for bit."""
    if isinstance(a, dict) or isinstance(b, dict):
        return isinstance(a, dict) and isinstance(b, dict) and a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, (tuple, list)) or isinstance(b, (tuple, list)):
        return isinstance(a, (tuple, list)) and isinstance(b, (tuple, list)) and len(a) == len(b) \
            and all(_same(x, y) for x, y in zip(a, b))
    a, b = np.asarray(a), np.asarray(b)
    return a.shape == b.shape and a.dtype == b.dtype and bool(np.array_equal(a, b, equal_nan=a.dtype.kind == "f"))


def _copy_action(action: Any) -> Any:
    """The action as the record keeps it: an array copied (the caller may reuse its buffer), a numpy scalar as a number."""
    if isinstance(action, np.ndarray):
        return action.item() if action.shape == () else action.copy()
    return action.item() if isinstance(action, np.generic) else action


class EpisodeRecord:
    """The current episode of an env as :func:`replay_episode` needs it: its start and its actions.

    ``start`` is None before the first reset, else ``{"seed", "options",
    "generators"}`` (a copy of the generators' state taken just before the
    reset: whatever the env's ``get_generators`` returned); ``actions`` the
    actions taken since, in order; ``last`` the last observation returned
    (held, not copied: an env that reuses its observation buffer holds the
    last one there too).
    """

    def __init__(self) -> None:
        self.start: dict | None = None
        self.actions: list = []
        self.last: Any = None

    def begin(self, seed: int | None, options: dict | None, generators: Any) -> None:
        """A reset is about to happen with ``seed`` and ``options``; ``generators`` is their state now (copied)."""
        self.start = {"seed": None if seed is None else int(seed), "options": copy.deepcopy(options),
                      "generators": copy.deepcopy(generators)}
        self.actions = []
        self.last = None

    def observe(self, obs: Any) -> None:
        """The observation the env returned last (the replay must end on it; copied only by :meth:`as_state`)."""
        self.last = obs

    def act(self, action: Any, obs: Any) -> None:
        """``action`` was taken and gave ``obs``."""
        self.actions.append(_copy_action(action))
        self.observe(obs)

    def as_state(self) -> dict:
        """A state tree of the record (what ``get_dynamic_state`` returns)."""
        return {"start": self.start, "actions": list(self.actions), "last": copy.deepcopy(self.last)}


def replay_episode(env: gym.Env, state: dict, set_generators: Callable[[Any], None]) -> None:
    """Rebuild ``env``'s episode from a record's ``state`` (:meth:`EpisodeRecord.as_state`).

    ``env`` (built with the same arguments) gets the recorded generators
    back through ``set_generators`` (a copy: the record stays as it was), is
    reset with the recorded ``seed`` and ``options``, and plays the recorded
    actions; its own ``reset`` and ``step`` record them again.  Nothing
    happens for a record taken before the first reset.

    Raises
    ------
    ChainFormatError
        If the replayed episode does not end on the recorded observation
        (the env draws from something the record does not hold, or the
        state comes from an env built with other arguments).
    """
    start = state["start"]
    if start is None:
        return
    set_generators(copy.deepcopy(start["generators"]))
    obs, _ = env.reset(seed=start["seed"], options=copy.deepcopy(start["options"]))
    for action in state["actions"]:
        obs = env.step(action)[0]
    if not _same(obs, state["last"]):
        raise ChainFormatError(f"{type(env.unwrapped).__name__}: replaying the checkpoint's episode "
                               f"({len(state['actions'])} actions) did not end on its last observation: the env "
                               "draws from a generator the checkpoint does not hold, or was built with other arguments")


class ReplayedEpisode:
    """An env checkpointed by replay: ``get_dynamic_state``/``set_dynamic_state`` from the :class:`EpisodeRecord` in ``self._record``.

    The env keeps ``self._record`` itself (``begin`` in ``reset``, with
    :meth:`episode_generators`; ``observe``/``act`` after each observation)
    and says which generators its episodes draw from:
    :meth:`episode_generators` returns their state, and
    :meth:`set_episode_generators` puts one back.
    """

    _record: EpisodeRecord

    def episode_generators(self) -> Any:
        """The state of the generators the env's episodes draw from (copied by the record)."""
        raise NotImplementedError

    def set_episode_generators(self, generators: Any) -> None:
        """Put back a state :meth:`episode_generators` returned."""
        raise NotImplementedError

    def get_dynamic_state(self) -> dict:
        """The episode's record (:meth:`EpisodeRecord.as_state`): all a checkpoint keeps of this env and those beneath."""
        return self._record.as_state()

    def set_dynamic_state(self, state: dict) -> None:
        """Continue from :meth:`get_dynamic_state`'s ``state`` by replaying it (:func:`replay_episode`)."""
        replay_episode(self, state, self.set_episode_generators)


class EpisodeReplay(ReplayedEpisode, gym.Wrapper):
    """A package's env made checkpointable by replay: :class:`EpisodeRecord` kept around its ``reset`` and ``step``.

    ``get_generators(env)`` returns the state of every generator the wrapped
    env draws from (default: :func:`np_random_of`, enough for an env that
    keeps gymnasium's seeding contract) and ``set_generators(env, state)``
    puts one back.  Observations, rewards, episode ends and ``info`` are the
    wrapped env's.
    """

    def __init__(self, env: gym.Env, get_generators: Callable[[gym.Env], Any] = np_random_of,
                 set_generators: Callable[[gym.Env, Any], None] | None = None):
        super().__init__(env)
        self._get_generators = get_generators
        self._set_generators = set_generators or _set_np_random
        self._record = EpisodeRecord()

    def episode_generators(self) -> Any:
        return self._get_generators(self.env)

    def set_episode_generators(self, generators: Any) -> None:
        self._set_generators(self.env, generators)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        self._record.begin(seed, options, self.episode_generators())
        obs, info = self.env.reset(seed=seed, options=options)
        self._record.observe(obs)
        return obs, info

    def step(self, action: Any):
        out = self.env.step(action)
        self._record.act(action, out[0])
        return out

    def get_dynamic_state(self) -> dict:
        """The episode's record (:meth:`EpisodeRecord.as_state`) and the generators' state now: all a checkpoint keeps of this env and those beneath."""
        now = None if self._record.start is None else copy.deepcopy(self.episode_generators())
        return {**super().get_dynamic_state(), "generators_now": now}

    def set_dynamic_state(self, state: dict) -> None:
        """Continue from :meth:`get_dynamic_state`'s ``state``: replay it (:func:`replay_episode`), then set the generators as they were.

        The second step matters for generators the env shares (the global
        ones a Labyrinth draws from): code outside the env may have drawn
        from them since the episode began, and the replay does not repeat
        those draws.
        """
        super().set_dynamic_state(state)
        if state["start"] is not None:
            self.set_episode_generators(copy.deepcopy(state["generators_now"]))


def _set_np_random(env: gym.Env, generator: np.random.Generator) -> None:
    env.unwrapped.np_random = generator
