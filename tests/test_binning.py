"""Float features never match silently: the hard-match warning, and obs_bins turning a Box into levels."""

from __future__ import annotations

import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium import spaces

from ibrl.agents import make_agent
from ibrl.core.encoders import BinningEncoder, make_encoder, mark_global_features
from ibrl.core.errors import ConfigError
from ibrl.metrics.float_features import FloatFeaturesWarning


def _run(agent, env, steps=30, seed=0):
    obs, _ = env.reset(seed=seed)
    agent.begin_episode(obs)
    for _ in range(steps):
        obs, r, term, trunc, _ = env.step(env.action_space.sample())
        agent.step(obs, r, term, trunc)
        if term or trunc:
            obs, _ = env.reset()
            agent.begin_episode(obs)


@pytest.mark.parametrize("name", ["nsm", "wnnm"])
def test_hard_match_warns_on_a_box_env(name):
    env = gymnasium.make("CartPole-v1")
    env.action_space.seed(0)
    params = {"metric": {"global_features": [0]}} if name == "wnnm" else {}
    with pytest.warns(FloatFeaturesWarning, match="obs_bins"):  # when the agent binds its metric to its chain
        agent = make_agent(name, env.observation_space, env.action_space, seed=0, **params)
    _run(agent, env)


def test_no_warning_on_multidiscrete_or_binned():
    space = spaces.MultiDiscrete([3, 4])
    agent = make_agent("nsm", space, spaces.Discrete(2), seed=0)
    binned = make_agent("nsm", gymnasium.make("CartPole-v1").observation_space, spaces.Discrete(2), seed=0,
                        obs_bins=6)
    with warnings.catch_warnings():
        warnings.simplefilter("error", FloatFeaturesWarning)
        agent.begin_episode(np.array([1, 2]))
        agent.step(np.array([2, 3]), 0.0, False, False)
        binned.begin_episode(np.zeros(4, dtype=np.float32))
        binned.step(np.full(4, 0.1, dtype=np.float32), 1.0, False, False)
    assert binned.chain.feature_levels == (6, 6, 6, 6)


def test_uniform_bins_match_a_brute_force_digitise():
    space = spaces.Box(low=np.array([-1.0, 0.0]), high=np.array([1.0, 10.0]), dtype=np.float64)
    enc = make_encoder(space, obs_bins=[4, 5])
    assert isinstance(enc, BinningEncoder) and enc.discrete and enc.feature_levels == (4, 5)
    rng = np.random.default_rng(0)
    for x in rng.uniform(space.low, space.high, size=(200, 2)):
        want = [min(int((x[0] + 1.0) / 2.0 * 4), 3), min(int(x[1] / 10.0 * 5), 4)]
        assert enc.encode(x).tolist() == want


def test_quantile_warmup_fixes_edges_from_the_first_observations():
    space = spaces.Box(-np.inf, np.inf, shape=(1,), dtype=np.float64)
    enc = make_encoder(space, obs_bins=4, obs_bins_warmup=100)
    sample = np.random.default_rng(1).normal(size=100)
    codes = [int(enc.encode(np.array([v]))[0]) for v in sample]
    assert codes[:99] == [2] * 99  # warming up: every observation aliases to bins // 2
    assert not enc.warming_up
    edges = np.quantile(sample, [0.25, 0.5, 0.75])
    later = np.random.default_rng(2).normal(size=50)
    assert [int(enc.encode(np.array([v]))[0]) for v in later] == np.searchsorted(edges, later, side="right").tolist()


def test_default_warmup_only_where_a_bound_is_infinite_and_globals_kept():
    space = spaces.Dict({"pos": spaces.Discrete(3), "x": spaces.Box(np.array([0.0, -np.inf]), np.array([1.0, np.inf]))})
    mark_global_features(space, [0])
    enc = make_encoder(space, obs_bins=2)
    assert enc.global_features == (0,) and enc.feature_levels == (3, 2, 2)
    assert enc.encode({"pos": 2, "x": np.array([0.9, 5.0])}).tolist() == [2, 1, 1]  # feature 2 warms up: 2 // 2


def test_bad_bin_options_raise_config_errors_that_say_what_to_do():
    cart = gymnasium.make("CartPole-v1").observation_space
    with pytest.raises(ConfigError, match="obs_bins_warmup"):
        make_encoder(cart, obs_bins=8, obs_bins_warmup=0)
    with pytest.raises(ConfigError, match="obs_bins"):
        make_encoder(cart, obs_bins=1)
    with pytest.raises(ConfigError, match="one int"):
        make_encoder(cart, obs_bins=[3, 3])
