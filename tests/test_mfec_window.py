"""Windowed MFEC follows its running scale: raw windows kept beside the keys, every key mapped again at each refresh."""

from __future__ import annotations

import pickle

import gymnasium
import numpy as np
import pytest
from gymnasium import spaces
from hypothesis import given, settings, strategies as st

from ibrl.agents import MFECAgent, make_agent
from ibrl.agents.mfec import ECTable
from ibrl.core import ConfigError
from ibrl.metrics.neighbour_index import BACKENDS
from tests.helpers import position_only_cartpole


def _brute_knn(keys, key, k):
    sq = ((keys - key) ** 2).sum(axis=1)
    return np.lexsort((np.arange(len(keys)), sq))[:k]


def _units(agent):
    """The window's map as numpy sees it: ``(raw - centre) / scale * weights`` on the observation part."""
    emb = agent._window
    offset, divisor = np.zeros(emb.width), np.ones(emb.width)
    offset[: emb.n_obs], divisor[: emb.n_obs] = emb.running.centre, emb.running.scale
    return lambda raw: (raw - offset) / divisor * emb.weights


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), capacity=st.integers(2, 50), k=st.integers(1, 9),
       backend=st.sampled_from(BACKENDS))
def test_a_rekeyed_table_answers_as_a_brute_force_knn_over_its_new_keys(seed, capacity, k, backend):
    rng = np.random.default_rng(seed)
    table = ECTable(3, capacity, backend=backend, tail=3, growth=1.0, raw_dim=3)
    scale, shift = 2.0, 0.0  # the current units: key = raw * scale + shift
    for clock in range(1, 120):
        raw = rng.normal(size=3)
        table.write(raw * scale + shift, float(rng.normal()), clock, raw)
        if clock % 40 == 0:  # new units: every stored key mapped again from its raw row
            scale, shift = scale * 0.5, shift - 1.0
            table.rekey(table.raw[: table.size] * scale + shift)
        live = table.keys[: table.size]
        # growth and LRU eviction keep each row's raw with its key
        assert np.array_equal(live, table.raw[: table.size] * scale + shift)
        query = rng.normal(size=3)
        rows, sq = table.knn(query, k)  # after a rekey the trees are rebuilt from the new keys
        assert rows.tolist() == _brute_knn(live, query, k).tolist()
        assert table.lookup(live[-1]) == table.size - 1  # the hit dictionary follows the keys


def test_rekey_and_write_refuse_inconsistent_rows():
    table = ECTable(2, 10, raw_dim=2)
    with pytest.raises(ConfigError, match="needs the raw vector"):
        table.write(np.zeros(2), 1.0, 1)
    table.write(np.zeros(2), 1.0, 1, np.zeros(2))
    with pytest.raises(ConfigError, match="rekey needs"):
        table.rekey(np.zeros((2, 2)))


def _play(agent, steps, seed=0):
    env = gymnasium.make("CartPole-v1")
    obs, _ = env.reset(seed=seed)
    action = agent.begin_episode(obs[[0, 2]])
    for _ in range(steps):
        obs, r, term, trunc, _ = env.step(action)
        action = agent.step(obs[[0, 2]], r, term, trunc)  # positions only: the window has to give the velocities
        if term or trunc:
            obs, _ = env.reset()
            action = agent.begin_episode(obs[[0, 2]])
    return agent


def _positions_agent(**params):
    box = spaces.Box(-5.0, 5.0, shape=(2,), dtype=np.float64)
    return MFECAgent(box, spaces.Discrete(2), window=2, scale_warmup=50, seed=3, **params)


def test_the_stored_keys_are_the_raw_windows_in_the_current_units_after_every_refresh():
    agent = _positions_agent()
    versions = set()
    for _ in range(4):  # the scale refreshes at 100, 200, 400, 800 windows
        _play(agent, 200)
        versions.add(agent._window.running.version)
        to_units = _units(agent)
        for table in agent.tables:
            assert table.raw is not None and table.size > 0
            assert np.array_equal(table.keys[: table.size], to_units(table.raw[: table.size]))
    assert agent._window.running.version >= 3 and len(versions) >= 3
    # and the values read are the brute-force kNN means over those keys
    key = agent.embed(np.array([0.01, -0.02]), 1, 1.0)
    for a, table in enumerate(agent.tables):
        rows = _brute_knn(to_units(table.raw[: table.size]), key, agent.k)
        assert np.isclose(agent.values_of(key, mark=False)[a], table.values[rows].mean())


def test_frozen_units_keep_no_raw_windows_and_learn_as_before():
    frozen = _play(_positions_agent(scale_refresh="frozen"), 600)
    assert all(t.raw is None for t in frozen.tables) and frozen._window.running.frozen
    again = _play(_positions_agent(scale_refresh="frozen"), 600)
    for a, b in zip(frozen.tables, again.tables):  # bit-identical under a seed
        assert np.array_equal(a.keys[: a.size], b.keys[: b.size]) and np.array_equal(a.values, b.values)
    with pytest.raises(ConfigError, match="scale_refresh must be one of"):
        _positions_agent(scale_refresh="weekly")


def test_a_refreshing_agent_is_bit_identical_under_a_seed_and_pickles():
    one, two = _play(_positions_agent(), 700), _play(_positions_agent(), 700)
    for a, b in zip(one.tables, two.tables):
        assert np.array_equal(a.keys[: a.size], b.keys[: b.size]) and np.array_equal(a.values[: a.size],
                                                                                     b.values[: b.size])
    restored = pickle.loads(pickle.dumps(one))
    _play(restored, 300, seed=5), _play(one, 300, seed=5)
    for a, b in zip(one.tables, restored.tables):
        assert np.array_equal(a.keys[: a.size], b.keys[: b.size]) and np.array_equal(a.raw[: a.size], b.raw[: b.size])


def test_an_agent_saved_before_the_refresh_option_goes_on_frozen():
    agent = _play(_positions_agent(scale_refresh="frozen"), 300)
    old = pickle.loads(pickle.dumps(agent))
    del old.__dict__["scale_refresh"]  # what a state file written before the option holds
    for table in old.tables:
        del table.__dict__["raw"], table.__dict__["raw_dim"]
    assert old.scale_refresh == "frozen" and old.get_params()["scale_refresh"] == "frozen"
    _play(old, 300, seed=1)  # it goes on writing keys without raw windows
    assert all(t.raw is None and t.raw_dim == 0 for t in old.tables)
    assert make_agent("mfec", agent.observation_space, agent.action_space, window=2).scale_refresh == "doubling"


@pytest.mark.slow
def test_refreshed_units_learn_positions_only_cartpole_better_than_frozen_ones():
    import ibrl

    returns = {}
    for refresh in ("doubling", "frozen"):
        env = position_only_cartpole()
        agent = make_agent("mfec", env.observation_space, env.action_space, seed=0, window=2, scale_refresh=refresh)
        result = ibrl.train(agent, env, 15_000, eval_env=position_only_cartpole(), seed=0, eval_episodes=5)
        returns[refresh] = result.metrics["eval_return_mean"]
    # measured on seed 0 (15k steps, 5 greedy episodes of at most 200): doubling 195.6, frozen 149.0;
    # the margin asked, 25, is about half the 46.6 measured
    assert returns["doubling"] >= returns["frozen"] + 25, returns


@pytest.mark.slow
def test_the_kernel_preset_learns_cartpole_in_refreshed_units():
    import ibrl

    env = gymnasium.make("CartPole-v1")
    agent = make_agent("kernel", env.observation_space, env.action_space, seed=0)
    assert type(agent.metric).__name__ == "WindowRBFMetric" and agent.metric.window == 1
    assert agent.metric.scale_refresh == "doubling"
    result = ibrl.train(agent, env, 8_000, eval_env=gymnasium.make("CartPole-v1"), seed=0, eval_episodes=5)
    # measured on seed 0 (8k steps, 5 greedy episodes): 180.8; with metric={"scale_refresh": "frozen"} 113.2
    # (on seed 1 both learn: 208.6 and 220.6; the refresh's gain is in the mean over seeds, see
    # docs/results/continuous/README.md); random play is about 22
    assert result.metrics["eval_return_mean"] > 145.0
