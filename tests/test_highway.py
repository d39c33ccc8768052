"""Tests of the highway-env adapter (ibrl.envs.highway) and the HighwayReflex behaviour.

highway-env runs at tens of steps per second, so the runs here are a few
dozen steps; the longer ones are marked slow.
"""

from __future__ import annotations

import math
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
from ibrl.core.errors import ResetNeeded
from gymnasium.utils.env_checker import check_env

import ibrl  # noqa: F401  (registers the ids)
from ibrl.envs.highway_reflex import HighwayReflex
from ibrl.core.arbiter import Arbiter
from ibrl.core.encoders import global_features_of, make_encoder
from ibrl.core.errors import ConfigError
from ibrl.envs.highway import (
    FASTER, IDLE, LANE_LEFT, LANE_RIGHT, SLOWER, DiscreteHighwayEnv, InvalidActionError,
)


@pytest.fixture(scope="module")
def env():
    e = DiscreteHighwayEnv()
    yield e
    e.close()


def _random_run(env, seed, steps, reflex=None):
    """``steps`` random actions from ``reset(seed)``, resetting after each episode; returns (collisions, fired)."""
    rng = np.random.default_rng(seed)
    obs, info = env.reset(seed=seed)
    collisions = fired = 0
    for _ in range(steps):
        action = int(rng.integers(5))  # drawn every step so both runs see the same random stream
        if reflex is not None:
            proposal = reflex.propose(obs, info)
            assert (proposal is not None) == (obs[3] == 0), (obs, proposal)  # fires exactly on ego-lane bucket 0
            if proposal is not None:
                action, fired = proposal, fired + 1
        obs, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            collisions += int(info["collision"])
            obs, info = env.reset()
    return collisions, fired


# -- spaces, mapping -----------------------------------------------------------------------


def test_spaces_and_global_features(env):
    assert env.action_space == gym.spaces.Discrete(5)
    assert env.observation_space == gym.spaces.MultiDiscrete([3, 3, 3, 3, 3])
    assert global_features_of(env.observation_space) == (0, 1)
    enc = make_encoder(env.observation_space)
    assert enc.global_features == (0, 1)
    assert enc.discrete and enc.feature_levels == (3, 3, 3, 3, 3)
    assert (LANE_LEFT, IDLE, LANE_RIGHT, FASTER, SLOWER) == (0, 1, 2, 3, 4)


def test_constructor_args_shape_the_spaces():
    e = DiscreteHighwayEnv(lanes_count=4, vehicles_count=5, ttc_horizon=6, ttc_thresholds=(1.0, 2.0, 4.0), duration=5)
    try:
        assert e.observation_space == gym.spaces.MultiDiscrete([4, 3, 4, 4, 4])
        assert e.highway.config["lanes_count"] == 4 and e.highway.config["vehicles_count"] == 5
        assert e.highway.config["observation"] == {"type": "TimeToCollision", "horizon": 6}
        assert e.highway.config["action"]["type"] == "DiscreteMetaAction"
        assert e.highway.observation_type.observe().shape == (3, 3, 6)
    finally:
        e.close()
    e = DiscreteHighwayEnv(config={"policy_frequency": 2, "collision_reward": -2}, ttc_horizon=3, duration=4)
    try:
        assert e.highway.config["collision_reward"] == -2 and e.highway.config["duration"] == 2.0
        assert e.highway.observation_type.observe().shape == (3, 3, 6)  # slots of 0.5 s
    finally:
        e.close()


def test_registered_id_makes_the_adapter():
    e = gym.make("ibrl/Highway-v0", duration=4, vehicles_count=5)
    try:
        assert isinstance(e.unwrapped, DiscreteHighwayEnv) and e.unwrapped.duration == 4
    finally:
        e.close()


def test_bad_arguments_raise():
    for kwargs in (
        {"duration": 0}, {"ttc_thresholds": (5.0, 2.0)}, {"ttc_thresholds": ()}, {"render_mode": "ascii"},
        {"ttc_horizon": 0}, {"config": {"lanes_count": 4}}, {"config": {"action": {"lateral": False}}},
    ):
        with pytest.raises(ConfigError):
            DiscreteHighwayEnv(**kwargs)


def test_grid_to_buckets_mapping(env):
    """The reduction of highway-env's (speed, lane, time) grid, on a grid made by hand."""
    env.reset(seed=0)
    grid = np.zeros((3, 3, 10), dtype=np.float32)
    grid[1, 0, 4:6] = 1.0  # left lane: first contact slot 4 -> 4 s -> near (3 <= 4 < 6)
    grid[1, 1, 1] = 0.5  # ego lane: 1 s -> imminent
    grid[1, 1, 7] = 1.0  # a later vehicle in the ego lane does not matter
    grid[0, 2, 0] = 1.0  # other speed rows do not enter the observation
    grid[2, 1, 0] = 1.0
    obs, extra = env._features(grid)
    assert obs[2:].tolist() == [1, 0, 2] == extra["ttc"].tolist()
    assert extra["ttc_seconds"].tolist() == [4.0, 1.0, math.inf]
    assert extra["ttc_by_speed"].tolist() == [[2, 2, 0], [1, 0, 2], [2, 0, 2]]
    assert obs[0] == extra["lane"] == env.highway.vehicle.lane_index[2]
    assert obs[1] == extra["speed_index"] == env.highway.vehicle.speed_index
    grid[1, 0, :] = 0.0
    grid[1, 0, 6] = 1.0  # exactly on a threshold (6 s) goes to the later bucket
    assert env._features(grid)[0][2] == 2
    grid[1, 1, :] = 0.0
    grid[1, 1, 3] = 0.5
    assert env._features(grid)[0][3] == 1


def test_check_env_passes():
    e = DiscreteHighwayEnv(vehicles_count=10)
    try:
        check_env(e.unwrapped, skip_render_check=True)
    finally:
        e.close()


def test_renders_rgb_array():
    e = DiscreteHighwayEnv(render_mode="rgb_array", vehicles_count=5)
    try:
        e.reset(seed=0)
        e.step(IDLE)
        frame = e.render()
        assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    finally:
        e.close()


def test_import_ibrl_does_not_import_highway_env():
    code = "import sys, ibrl, ibrl.envs; assert 'highway_env' not in sys.modules, 'highway_env imported'"
    subprocess.run([sys.executable, "-c", code], check=True)


# -- short runs -------------------------------------------------------------------------------


def test_observations_stay_in_space_over_a_random_run(env):
    rng = np.random.default_rng(7)
    obs, info = env.reset(seed=7)
    assert info["action"] is None
    for _ in range(30):
        assert env.observation_space.contains(obs), obs
        assert info["ttc"].tolist() == obs[2:].tolist()
        assert (info["lane"], info["speed_index"]) == (obs[0], obs[1])
        assert info["collision"] == bool(info["crashed"])
        assert {"speed", "crashed", "rewards"} <= set(info)
        if info["lane"] == 0:
            assert obs[2] == 0  # no lane on the left: highway pads it as "collide at once"
        if info["lane"] == env.lanes_count - 1:
            assert obs[4] == 0
        obs, reward, terminated, truncated, info = env.step(int(rng.integers(5)))
        assert isinstance(reward, float) and 0.0 <= reward <= 1.0
        if terminated:
            assert info["collision"]
        if terminated or truncated:
            obs, info = env.reset()


def test_same_seed_same_observations():
    a, b = DiscreteHighwayEnv(vehicles_count=10), DiscreteHighwayEnv(vehicles_count=10)
    try:
        for e in (a, b):
            e.reset(seed=99)  # a reset in between must not leak into the next seeded one
        actions = np.random.default_rng(1).integers(5, size=12).tolist()
        traces = []
        for e in (a, b):
            obs, info = e.reset(seed=3)
            trace = [(obs.tolist(), info["ttc_seconds"].tolist())]
            for act in actions:
                obs, r, terminated, truncated, info = e.step(act)
                trace.append((obs.tolist(), info["ttc_seconds"].tolist(), r, terminated))
                if terminated or truncated:
                    break
            traces.append(trace)
        assert traces[0] == traces[1]
    finally:
        a.close()
        b.close()


def test_duration_truncates_and_bad_actions_raise():
    e = DiscreteHighwayEnv(duration=3, vehicles_count=5)
    try:
        with pytest.raises(ResetNeeded):
            e.step(IDLE)
        e.reset(seed=0)
        for action in (5, -1, 1.5, "IDLE"):
            with pytest.raises(InvalidActionError):
                e.step(action)
        for k in range(1, 4):
            _, _, terminated, truncated, _ = e.step(np.int64(IDLE))
            if terminated:
                break
            assert truncated == (k == 3)
    finally:
        e.close()


# -- the reflex --------------------------------------------------------------------------------


def test_reflex_fires_on_imminent_collision_and_abstains_otherwise():
    reflex = HighwayReflex()
    assert reflex.propose(None, {"ttc": np.array([2, 0, 2]), "lane": 1}) == SLOWER
    assert reflex.propose(None, {"ttc": [0, 0, 0]}) == SLOWER
    for ttc in ([2, 1, 2], [0, 2, 0], [2, 2, 2], [1, 1, 1]):
        assert reflex.propose(None, {"ttc": ttc, "lane": 1}) is None
    assert reflex.propose(None, {}) is None
    assert reflex.propose(None, {"proximity": [0] * 8}) is None
    assert reflex.activations == 2
    with pytest.raises(ConfigError):
        reflex.propose(None, {"ttc": [0, 0]})


def test_reflex_variants_and_params():
    swerve = HighwayReflex(prefer="lane_change", lanes_count=3)
    assert swerve.propose(None, {"ttc": [2, 0, 1], "lane": 1}) == LANE_LEFT
    assert swerve.propose(None, {"ttc": [2, 0, 2], "lane": 1}) == LANE_RIGHT  # ties go right
    assert swerve.propose(None, {"ttc": [2, 0, 2], "lane": 0}) == LANE_RIGHT  # no lane on the left
    assert swerve.propose(None, {"ttc": [2, 0, 2], "lane": 2}) == LANE_LEFT  # no lane on the right
    assert swerve.propose(None, {"ttc": [1, 0, 1], "lane": 1}) == SLOWER  # no safe lane: brake
    assert HighwayReflex(imminent_bucket=1).propose(None, {"ttc": [2, 1, 2]}) == SLOWER
    params = HighwayReflex(name="brake", imminent_bucket=1).get_params()
    assert params["name"] == "brake" and params["imminent_bucket"] == 1 and params["prefer"] == "slower"
    assert "HighwayReflex(name='brake'" in repr(HighwayReflex(name="brake"))
    with pytest.raises(ConfigError):
        HighwayReflex(prefer="swerve")


def test_reflex_layers_in_the_arbiter():
    arbiter = Arbiter([HighwayReflex()])
    decision = arbiter.decide(None, {"ttc": [2, 0, 2]}, proposal=FASTER)
    assert (decision.action, decision.layer, decision.overridden) == (SLOWER, "reflex", True)
    decision = arbiter.decide(None, {"ttc": [2, 2, 2]}, proposal=FASTER)
    assert (decision.action, decision.layer) == (FASTER, "learner")


@pytest.mark.slow
def test_reflex_does_not_crash_more_than_random():
    """Random driving with and without the reflex on top, 3 seeds x 40 steps each."""
    env = DiscreteHighwayEnv()
    try:
        runs = [(_random_run(env, s, 40), _random_run(env, s, 40, HighwayReflex())) for s in (0, 1, 2)]
    finally:
        env.close()
    random_collisions = sum(r[0] for r, _ in runs)
    reflex_collisions = sum(x[0] for _, x in runs)
    assert sum(x[1] for _, x in runs) > 0  # the reflex did fire (on ttc bucket 0)
    assert reflex_collisions <= random_collisions, runs
