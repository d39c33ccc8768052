"""``ibrl/MiniGrid-v0``: a MiniGrid task with its egocentric view as integer features, and an action subset.

:class:`MiniGridEgocentric` makes the ``minigrid`` package's env ``task``
(default ``MiniGrid-MemoryS7-v0``; minigrid 3.x) and re-expresses what it
shows in a form hard-match metrics compare exactly.

What minigrid gives (``MiniGridEnv.gen_obs``): a dict with ``image``, the
agent's ``V x V`` egocentric view (``agent_view_size``, 7 by default;
occluded cells masked as ``unseen``), a uint8 array ``image[i, j] =
(OBJECT_IDX, COLOR_IDX, STATE)`` with ``i`` the column (left to right as the
agent faces) and ``j`` the row (far to near; the agent stands at ``(V // 2,
V - 1)``); ``direction``, the compass heading 0-3 (east, south, west,
north); and ``mission``, a string.

The observation here, ``MultiDiscrete([4] + [198] * V * V)``::

    index        feature     value
    0            direction   minigrid's direction, 0-3             (global)
    1 + i*V + j  cell (i, j) OBJECT + 11 * (COLOR + 6 * STATE)       (local)

Each cell's code is a bijection of minigrid's triple (11 object types, 6
colours, 3 door states: 198 codes), so the view is kept whole and
:func:`decode_view` gives the image back exactly.  Why the whole view and
not a hand-picked summary (say "which object is in front"): a hard match
is only as good as its observation's aliasing, and on the Memory tasks the
two things to tell apart, the start room's object and the branch of the
split, appear in different cells at different steps; a summary chosen for
one task would hide them on another.  Equality of the whole view is one
hash compare per instance for ``nsm``; ``wnnm`` matches the heading exactly
(the compass, as on the Khepera) and counts equal cells.  The mission is
dropped: it is one fixed sentence on the Memory tasks (and on most
MiniGrid tasks), and a task whose mission changes raises
:class:`~ibrl.core.errors.ObservationError` at the reset that changes it
instead of being aliased silently.

Actions: ``actions`` names the subset of minigrid's ``Actions`` to offer,
in order; ``Discrete(len(actions))`` maps index ``k`` to
``actions[k]``.  The default, ``("left", "right", "forward")``, is what the
Memory tasks need: there ``pickup`` is turned into ``toggle``, which does
nothing to a key or a ball, and ``drop``, ``toggle`` and ``done`` do nothing
either, so the four others only waste steps (and a quarter of the random
exploration each).  ``actions="all"`` offers minigrid's seven.

Reward, termination and truncation are minigrid's (Memory: ``1 - 0.9 *
step_count / max_steps`` on reaching the matching object, 0 on the other
one, truncation after ``max_steps``, by default ``5 * size**2``: 245 on
S7).  ``max_steps`` (``None``: the task's default) is passed to the task.
``info``: minigrid's (empty), plus ``true_state`` = ``(x, y, direction,
layout)``, the agent's pose and a 48-bit hash of the grid (minigrid's
``hash``), for the ``pose_q`` oracle and the neighbour-purity diagnostics.

The evaluation figure ``success`` (:class:`MiniGridFigures`, registered for
this env) is the fraction of evaluation episodes that ended with a positive
reward (on Memory: at the matching object).

Seeding is minigrid's: ``reset(seed=s)`` reseeds the task's ``np_random``,
which draws the layout (Memory: the start room's object, the order of the
two at the split, the start cell), so equal seeds and actions give the same
episode as ``gymnasium.make(task)`` does.
"""

from __future__ import annotations

import math
import operator
from pathlib import Path
from typing import Any, Sequence

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ibrl.core.encoders import mark_global_features
from ibrl.core.errors import ConfigError, InvalidActionError, ObservationError, ResetNeeded
from ibrl.core.evaluation import EvalEpisode, register_env_figures
from ibrl.envs.replay import EpisodeRecord, ReplayedEpisode

__all__ = ["MiniGridEgocentric", "MiniGridFigures", "encode_view", "decode_view", "N_CELL_CODES", "DIRECTION", "DEFAULT_ACTIONS"]

#: minigrid's OBJECT_TO_IDX, COLOR_TO_IDX and STATE_TO_IDX sizes (checked against the package at construction)
N_OBJECTS, N_COLORS, N_STATES = 11, 6, 3
N_CELL_CODES = N_OBJECTS * N_COLORS * N_STATES
#: feature position of the heading; the view's cells follow it
DIRECTION = 0
DEFAULT_ACTIONS = ("left", "right", "forward")


def encode_view(image: np.ndarray, direction: int) -> np.ndarray:
    """minigrid's ``(V, V, 3)`` view and heading as ``[direction, code of cell (0, 0), (0, 1), ...]`` (int64)."""
    image = np.asarray(image)
    if image.ndim != 3 or image.shape[0] != image.shape[1] or image.shape[2] != 3:
        raise ObservationError(f"minigrid view: expected an image of shape (V, V, 3), got {image.shape}")
    obj, color, state = (image[..., k].astype(np.int64) for k in range(3))
    if obj.max() >= N_OBJECTS or color.max() >= N_COLORS or state.max() >= N_STATES:
        raise ObservationError("minigrid view: a cell's (object, colour, state) is outside minigrid's "
                               f"{N_OBJECTS} x {N_COLORS} x {N_STATES} encoding")
    codes = obj + N_OBJECTS * (color + N_COLORS * state)
    return np.concatenate([[int(direction)], codes.reshape(-1)]).astype(np.int64)


def decode_view(features: Sequence[int]) -> tuple[np.ndarray, int]:
    """``(image, direction)`` back from :func:`encode_view`'s features, exactly (uint8 image as minigrid's)."""
    f = np.asarray(features, dtype=np.int64)
    side = int(round((f.size - 1) ** 0.5))
    codes = f[1:].reshape(side, side)
    image = np.stack([codes % N_OBJECTS, (codes // N_OBJECTS) % N_COLORS, codes // (N_OBJECTS * N_COLORS)], axis=-1)
    return image.astype(np.uint8), int(f[DIRECTION])


class MiniGridEgocentric(ReplayedEpisode, gym.Env):
    """A MiniGrid ``task`` with integer view features and an action subset (see the module docstring).

    ``task`` is a minigrid gymnasium id; ``actions`` the names of the
    minigrid actions offered (or ``"all"``); ``max_steps`` the task's own
    step limit (``None``: its default); ``agent_view_size`` minigrid's
    (odd, >= 3; ``None``: 7); ``render_mode`` minigrid's (``None`` or
    ``"rgb_array"``).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, task: str = "MiniGrid-MemoryS7-v0", actions: Sequence[str] | str = DEFAULT_ACTIONS,
                 max_steps: int | None = None, agent_view_size: int | None = None, render_mode: str | None = None):
        import minigrid  # noqa: F401  (registers the MiniGrid-* ids); here: `import ibrl` does not need minigrid
        from minigrid.core.actions import Actions
        from minigrid.core.constants import COLOR_TO_IDX, OBJECT_TO_IDX, STATE_TO_IDX
        from minigrid.minigrid_env import MiniGridEnv

        if (len(OBJECT_TO_IDX), len(COLOR_TO_IDX), len(STATE_TO_IDX)) != (N_OBJECTS, N_COLORS, N_STATES):
            raise ConfigError("env: this minigrid's cell encoding differs from the one ibrl.envs.minigrid maps "
                              f"({len(OBJECT_TO_IDX)} objects, {len(COLOR_TO_IDX)} colours, {len(STATE_TO_IDX)} states)")
        if render_mode not in (None, "rgb_array"):
            raise ConfigError(f"env.render_mode must be null or 'rgb_array', got {render_mode!r}")
        self.task = task
        self.actions = actions
        self.max_steps = max_steps
        self.agent_view_size = agent_view_size
        self.render_mode = render_mode

        names = [a.name for a in Actions] if actions == "all" else list(actions)
        unknown = [n for n in names if n not in Actions.__members__]
        if not names or unknown or len(set(names)) != len(names):
            raise ConfigError(f"env.actions must be distinct names among {list(Actions.__members__)} or 'all', "
                              f"got {actions!r}")
        self.action_names = tuple(names)
        self._minigrid_actions = tuple(int(Actions[n]) for n in names)

        kwargs: dict[str, Any] = {}
        if max_steps is not None:
            if isinstance(max_steps, bool) or not isinstance(max_steps, int) or max_steps < 1:
                raise ConfigError(f"env.max_steps must be an integer >= 1 or null, got {max_steps!r}")
            kwargs["max_steps"] = max_steps
        if agent_view_size is not None:
            if isinstance(agent_view_size, bool) or not isinstance(agent_view_size, int) \
                    or agent_view_size < 3 or agent_view_size % 2 == 0:
                raise ConfigError(f"env.agent_view_size must be an odd integer >= 3 or null, got {agent_view_size!r}")
            kwargs["agent_view_size"] = agent_view_size
        try:
            self.minigrid = gym.make(task, render_mode=render_mode, disable_env_checker=True, **kwargs)
        except gym.error.Error as exc:
            raise ConfigError(f"env.task={task}: {exc}") from None
        if not isinstance(self.minigrid.unwrapped, MiniGridEnv):
            raise ConfigError(f"env.task={task} is not a MiniGrid env ({type(self.minigrid.unwrapped).__name__})")
        side = int(self.minigrid.unwrapped.agent_view_size)
        self.observation_space = spaces.MultiDiscrete([4] + [N_CELL_CODES] * side * side, dtype=np.int64)
        mark_global_features(self.observation_space, (DIRECTION,))
        self.action_space = spaces.Discrete(len(self._minigrid_actions))
        self._mission: str | None = None
        self._ready = False
        self._record = EpisodeRecord()

    def _observe(self, obs: dict, info: dict) -> tuple[np.ndarray, dict]:
        grid_env = self.minigrid.unwrapped
        pos = grid_env.agent_pos
        layout = int(grid_env.hash(size=12), 16)
        return encode_view(obs["image"], obs["direction"]), \
            {**info, "true_state": (int(pos[0]), int(pos[1]), int(grid_env.agent_dir), layout)}

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        self._record.begin(seed, options, self.episode_generators())
        super().reset(seed=seed)
        obs, info = self.minigrid.reset(seed=seed, options=options)
        if self._mission is None:
            self._mission = obs["mission"]
        elif obs["mission"] != self._mission:
            raise ObservationError(f"env.task={self.task}: the mission changed from {self._mission!r} to "
                                   f"{obs['mission']!r}; ibrl.envs.minigrid drops the mission, so it must be fixed")
        self._ready = True
        features, info = self._observe(obs, info)
        self._record.observe(features)
        return features, info

    def step(self, action):
        if isinstance(action, np.ndarray) and action.shape == ():
            action = action.item()
        try:
            k = operator.index(action)
        except TypeError:
            raise InvalidActionError(f"minigrid actions are integers 0..{self.action_space.n - 1} "
                                     f"({', '.join(self.action_names)}), got {action!r}") from None
        if not 0 <= k < self.action_space.n:
            raise InvalidActionError(f"minigrid actions are integers 0..{self.action_space.n - 1} "
                                     f"({', '.join(self.action_names)}), got {k}")
        if not self._ready:
            raise ResetNeeded("call reset() before step() (and after the episode ended)")
        obs, reward, terminated, truncated, info = self.minigrid.step(self._minigrid_actions[k])
        if terminated or truncated:
            self._ready = False
        features, info = self._observe(obs, info)
        self._record.act(k, features)
        return features, float(reward), bool(terminated), bool(truncated), info

    # --------------------------------------------------------------- resume
    def episode_generators(self):
        """The MiniGrid env's ``np_random``, which lays out each episode's grid (MiniGrid's grid is not plain data: a checkpoint replays the episode)."""
        return self.minigrid.unwrapped.np_random

    def set_episode_generators(self, generators) -> None:
        self.minigrid.unwrapped.np_random = generators

    def render(self):
        return self.minigrid.render()

    def close(self):
        minigrid = getattr(self, "minigrid", None)
        if minigrid is not None:
            minigrid.close()


class MiniGridFigures:
    """``success``: the fraction of evaluation episodes with a positive reward (an EnvFigures hook)."""

    info_keys = ()

    def figures(self, env: Any, episodes: Sequence[EvalEpisode]) -> dict[str, float]:
        won = [any(r > 0 for r in ep.rewards) for ep in episodes]
        return {"success": float(np.mean(won)) if won else math.nan}

    def plots(self, env: Any, episodes: Sequence[EvalEpisode], out_dir: Path, title: str) -> list[Path]:
        return []


register_env_figures(MiniGridEgocentric, MiniGridFigures)
