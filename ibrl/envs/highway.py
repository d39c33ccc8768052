"""``ibrl/Highway-v0``: highway-env's ``highway-fast-v0`` with a small discrete observation.

:class:`DiscreteHighwayEnv` runs highway-env's ``HighwayEnvFast`` (the class
behind ``highway-fast-v0``) headless, observing with its ``TimeToCollision``
observation, and turns that grid into five integer features.

What highway-env 1.12 gives (``observation.TimeToCollisionObservation`` and
``finite_mdp.compute_ttc_grid``): a float32 array of shape
``(3, 3, T)``, ``T = int(horizon * policy_frequency)``, values in
``{0, 0.5, 1}``:

- axis 0, ego *speed*: the ego's target-speed index minus one, itself, plus
  one (clamped at the ends, so at the slowest speed rows 0 and 1 are equal).
  The grid is computed as if the ego drove at that speed;
- axis 1, *lane*: lane index minus one (left; lane 0 is the leftmost), the
  ego's lane, plus one (right).  A lane that does not exist (left of lane 0,
  right of the last lane) is padded with 1 everywhere: "collide at once";
- axis 2, *time*: slot ``t`` covers ``[t, t+1) / policy_frequency`` seconds.
  For every other vehicle whose speed differs from the hypothetical ego speed,
  the time to reach three relative positions is ``distance / (v_ego -
  v_other)``: centres level (cost 1) and bumpers touching / rear clearing,
  ``distance -+ (L_ego + L_other) / 2`` (cost 0.5); each positive time marks
  the slots ``floor`` and ``ceil`` of ``ttc * policy_frequency`` of the
  other vehicle's *current* lane with the largest cost.  The distance is signed along the lane, so a
  faster vehicle closing in from *behind* marks the grid too: the grid does
  not say whether a threat is ahead or behind.

Hence the first non-zero slot ``t*`` of a row is ``floor(ttc_min *
policy_frequency)`` of the earliest predicted contact in that lane, and
``t* / policy_frequency`` a lower bound on it (within one slot).

The mapping to this env's observation (``MultiDiscrete``)::

    index  feature        levels                   global
    0      lane           lanes_count (0 = left)   yes
    1      speed_index    len(target_speeds) (3)   yes
    2      ttc left lane  len(ttc_thresholds) + 1  no
    3      ttc ego lane   len(ttc_thresholds) + 1  no
    4      ttc right lane len(ttc_thresholds) + 1  no

``lane`` is ``vehicle.lane_index[2]`` (the lane the ego is in, not the one it
is changing to) and ``speed_index`` the ego's target-speed index (highway's
defaults: 20, 25, 30 m/s), both exactly what the grid is centred on.  The ttc
features read row 1 (the ego's current target speed): with ``s = t* /
policy_frequency`` seconds (``inf`` when the row is all zero within the
horizon), the bucket is the number of ``ttc_thresholds`` that are ``<= s``.
With the defaults ``(3.0, 6.0)``: 0 = imminent (contact within 3 s, i.e.
within three decisions), 1 = near (3 to 6 s), 2 = far or none within
``ttc_horizon``.  (Imminent at 3 s rather than 2 s because a SLOWER takes
about a second to bite: over 20 seeds x 40 random steps, the
:class:`~ibrl.envs.highway_reflex.HighwayReflex` layer cut collisions from
46 to 37 with ``(3, 6)`` and only to 41 with ``(2, 5)``.)  A missing lane
reads 0 (highway's padding), so "bucket 0" also means "you cannot go there".

Actions are highway-env's ``DiscreteMetaAction``, ``Discrete(5)``:
0 LANE_LEFT, 1 IDLE, 2 LANE_RIGHT, 3 FASTER, 4 SLOWER (module constants
below).  One step is one decision, ``1 / policy_frequency`` s of simulated
time (highway's default 1 Hz; 5 simulation frames).  The reward is
highway-env's: ``-1 * crashed + 0.1 * right_lane + 0.4 * speed`` (the last
two in [0, 1]) mapped from [-1, 0.5] onto [0, 1], times ``on_road``.  The
episode terminates on a crash and is truncated after ``duration`` steps;
stepping on after the end continues highway's simulation, as highway-env
does.

``info`` is highway-env's (``speed``, ``crashed``, ``action``, ``rewards``)
plus ``collision`` (``bool(info["crashed"])``), ``ttc`` (the three buckets,
left/ego/right, equal to ``obs[2:5]``), ``ttc_seconds`` (the three lower
bounds ``s``, ``inf`` for none), ``ttc_by_speed`` (a 3 x 3 array of buckets,
rows = the grid's slower / current / faster speed rows, columns = left / ego /
right; row 1 is ``ttc``; a threat ahead comes later in the slower row, one
from behind sooner), ``lane`` and ``speed_index``.  At reset
highway-env puts a randomly *sampled* action in ``info["action"]``; this env
sets it to ``None`` (no action led to the first observation), which also
keeps ``reset(seed=...)`` infos deterministic.

Seeding: ``reset(seed=s)`` seeds highway-env's generator with ``s`` (which
draws the road and traffic), so equal seeds and actions give equal episodes;
``reset()`` continues the stream.

Cost: highway-env is pure Python (its traffic simulation is most of a
step; the reduction here adds well under 1%), so a step costs thousands of
CartPole steps; the measured figures are on the benchmarks page
(``docs/benchmarks.md``).

``gymnasium.utils.env_checker.check_env(env.unwrapped, skip_render_check=True)``
passes without a warning.  The render check is skipped because, for an env
made with ``gymnasium.make``, it opens every declared render mode, ``"human"``
(a pygame window) included; ``"rgb_array"`` works headless (pygame prints
"XDG_RUNTIME_DIR is invalid or not set" to stderr on machines without a
session; harmless).  Without a spec, ``check_env`` warns that it cannot test
the other render modes.
"""

from __future__ import annotations

import math
import operator
from typing import Any, Mapping, Sequence

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ibrl.core.encoders import mark_global_features
from ibrl.core.errors import ConfigError, InvalidActionError, ResetNeeded
from ibrl.envs.replay import EpisodeRecord, ReplayedEpisode

__all__ = [
    "DiscreteHighwayEnv", "InvalidActionError", "ACTION_NAMES",
    "LANE_LEFT", "IDLE", "LANE_RIGHT", "FASTER", "SLOWER",
]

LANE_LEFT, IDLE, LANE_RIGHT, FASTER, SLOWER = range(5)
ACTION_NAMES = ("LANE_LEFT", "IDLE", "LANE_RIGHT", "FASTER", "SLOWER")

#: feature positions in the observation
LANE, SPEED, TTC_LEFT, TTC_EGO, TTC_RIGHT = range(5)


def _action_index(action: Any) -> int:
    if isinstance(action, np.ndarray) and action.shape == ():
        action = action.item()
    try:
        a = operator.index(action)
    except TypeError:
        raise InvalidActionError(f"highway actions are integers 0..4, got {action!r}") from None
    if not 0 <= a < 5:
        raise InvalidActionError(f"highway actions are integers 0..4 ({', '.join(ACTION_NAMES)}), got {a}")
    return a


class DiscreteHighwayEnv(ReplayedEpisode, gym.Env):
    """highway-fast with the TimeToCollision grid reduced to ``[lane, speed, ttc_left, ttc_ego, ttc_right]``.

    ``duration`` is in steps (decisions); ``lanes_count`` and
    ``vehicles_count`` are highway-env's; ``ttc_horizon`` (s) is the
    TimeToCollision horizon; ``ttc_thresholds`` (s, increasing) cut the
    time to collision into buckets; ``config`` is merged into highway-env's
    config (``policy_frequency``, ``vehicles_density``, ``collision_reward``,
    ...; not the three keys above, which are constructor arguments; the
    observation type stays ``TimeToCollision`` with ``ttc_horizon`` and the
    action type ``DiscreteMetaAction``, other keys of theirs pass); ``render_mode`` is ``None``, ``"rgb_array"``
    or ``"human"``.
    """

    # info_counters: what a run counts per episode (episodes.csv, metrics.json, the progress line)
    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 2, "info_counters": {"collisions": "collision"}}

    def __init__(
        self,
        duration: int = 30,
        lanes_count: int = 3,
        vehicles_count: int = 20,
        ttc_horizon: int = 10,
        ttc_thresholds: Sequence[float] = (3.0, 6.0),
        config: Mapping[str, Any] | None = None,
        render_mode: str | None = None,
    ):
        if int(duration) < 1:
            raise ConfigError(f"duration must be at least 1 step, got {duration}")
        if int(lanes_count) < 1:
            raise ConfigError(f"lanes_count must be at least 1, got {lanes_count}")
        if int(vehicles_count) < 0:
            raise ConfigError(f"vehicles_count must be >= 0, got {vehicles_count}")
        thresholds = tuple(float(t) for t in ttc_thresholds)
        if not thresholds or any(b <= a for a, b in zip(thresholds, thresholds[1:])) or thresholds[0] <= 0:
            raise ConfigError(f"ttc_thresholds must be positive and strictly increasing, got {ttc_thresholds}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ConfigError(f"render_mode must be None or one of {self.metadata['render_modes']}, got {render_mode!r}")
        self.duration = int(duration)
        self.lanes_count = int(lanes_count)
        self.vehicles_count = int(vehicles_count)
        self.ttc_horizon = ttc_horizon
        self.ttc_thresholds = thresholds
        self.config = dict(config or {})
        self.render_mode = render_mode

        # Imported here so that `import ibrl` does not pay for highway-env (and pygame).
        from highway_env.envs.highway_env import HighwayEnvFast

        extra = dict(self.config)
        clashes = sorted({"duration", "lanes_count", "vehicles_count"} & set(extra))
        if clashes:
            raise ConfigError(f"pass {', '.join(clashes)} as constructor arguments, not in config")
        observation = {**dict(extra.pop("observation", {}) or {}), "type": "TimeToCollision", "horizon": ttc_horizon}
        action = {**dict(extra.pop("action", {}) or {}), "type": "DiscreteMetaAction"}
        if action.get("longitudinal") is False or action.get("lateral") is False:
            raise ConfigError("DiscreteHighwayEnv needs both lateral and longitudinal meta-actions")
        hw_config = {**extra, "lanes_count": self.lanes_count, "vehicles_count": self.vehicles_count}
        hw_config.update(observation=observation, action=action)
        self.policy_frequency = float(hw_config.get("policy_frequency", HighwayEnvFast.default_config()["policy_frequency"]))
        if int(float(ttc_horizon) * self.policy_frequency) < 1:
            raise ConfigError(f"ttc_horizon * policy_frequency must give at least one time slot, got {ttc_horizon}")
        hw_config["duration"] = self.duration / self.policy_frequency  # highway counts seconds
        self.highway = HighwayEnvFast(config=hw_config, render_mode=render_mode)
        self.metadata = {**self.metadata, "render_fps": self.highway.metadata.get("render_fps", 2)}

        self.n_speeds = int(len(self.highway.vehicle.target_speeds))
        self.n_ttc_levels = len(thresholds) + 1
        self._thresholds = np.array(thresholds)
        self.observation_space = spaces.MultiDiscrete(
            [self.lanes_count, self.n_speeds] + [self.n_ttc_levels] * 3, dtype=np.int64
        )
        mark_global_features(self.observation_space, (LANE, SPEED))
        self.action_space = spaces.Discrete(5)
        self._steps = 0
        self._ready = False
        self._record = EpisodeRecord()

    # -- the mapping -------------------------------------------------------------------
    def _features(self, grid: np.ndarray) -> tuple[np.ndarray, dict]:
        vehicle = self.highway.vehicle
        lane = min(max(int(vehicle.lane_index[2]), 0), self.lanes_count - 1)
        speed_index = min(max(int(vehicle.speed_index), 0), self.n_speeds - 1)
        # seconds[v, l]: first marked slot of lane l (left/ego/right) at speed v (slower/current/faster)
        hit = np.asarray(grid) > 0
        seconds = np.where(hit.any(axis=2), hit.argmax(axis=2) / self.policy_frequency, math.inf)
        buckets = np.searchsorted(self._thresholds, seconds, side="right").astype(np.int64)
        obs = np.array([lane, speed_index, *buckets[1].tolist()], dtype=np.int64)
        extra = {
            "ttc": buckets[1].copy(),
            "ttc_seconds": seconds[1].copy(),
            "ttc_by_speed": buckets,
            "lane": lane,
            "speed_index": speed_index,
        }
        return obs, extra

    def _info(self, hw_info: dict, extra: dict) -> dict:
        info = dict(hw_info)
        if isinstance(info.get("rewards"), dict):
            info["rewards"] = dict(info["rewards"])
        info["collision"] = bool(info.get("crashed", False))
        info.update(extra)
        return info

    # -- gymnasium API ---------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        self._record.begin(seed, options, self.episode_generators())
        super().reset(seed=seed)
        grid, hw_info = self.highway.reset(seed=seed, options=options)
        hw_info["action"] = None
        self._steps = 0
        self._ready = True
        obs, extra = self._features(grid)
        self._record.observe(obs)
        return obs, self._info(hw_info, extra)

    def step(self, action):
        a = _action_index(action)
        if not self._ready:
            raise ResetNeeded("call reset() before step()")
        grid, reward, terminated, truncated, hw_info = self.highway.step(a)
        self._steps += 1
        truncated = bool(truncated) or self._steps >= self.duration
        terminated = bool(terminated)
        obs, extra = self._features(grid)
        self._record.act(a, obs)
        return obs, float(reward), terminated, truncated and not terminated, self._info(hw_info, extra)

    # -- resume ----------------------------------------------------------------------------
    def episode_generators(self):
        """highway-env's ``np_random``, from which it places and drives the other vehicles (its road is not plain data: a checkpoint replays the episode)."""
        return self.highway.np_random

    def set_episode_generators(self, generators) -> None:
        self.highway.np_random = generators

    def render(self):
        if self.render_mode is None:
            gym.logger.warn("DiscreteHighwayEnv.render() called with render_mode=None; pass render_mode='rgb_array'")
            return None
        return self.highway.render()

    def close(self):
        highway = getattr(self, "highway", None)
        if highway is not None:
            highway.close()
