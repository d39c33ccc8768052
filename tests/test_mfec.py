"""MFEC: table values equal a brute-force kNN, max updates at episode end, LRU eviction, pickling, CartPole."""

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


def _brute_knn(keys, key, k):
    sq = ((keys - key) ** 2).sum(axis=1)
    return np.lexsort((np.arange(len(keys)), sq))[:k]


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 10_000), dim=st.integers(1, 5), capacity=st.integers(1, 60), k=st.integers(1, 12),
       backend=st.sampled_from(BACKENDS))
def test_table_knn_equals_brute_force_with_writes_and_evictions(seed, dim, capacity, k, backend):
    rng = np.random.default_rng(seed)
    table = ECTable(dim, capacity, backend=backend, tail=3, growth=1.0)
    pool = rng.normal(size=(40, dim))  # a finite pool, so exact hits (max updates) happen too
    stored: dict[bytes, float] = {}
    for clock in range(1, 200):
        key = pool[rng.integers(len(pool))] if rng.random() < 0.5 else rng.normal(size=dim)
        value = float(rng.normal())
        table.write(key, value, clock)
        live = table.keys[: table.size]
        assert table.size == min(capacity, table.size) and len({r.tobytes() for r in live}) == table.size
        if key.tobytes() in stored:
            stored[key.tobytes()] = max(stored[key.tobytes()], value)
        else:
            stored[key.tobytes()] = value
        row = table.lookup(key)
        assert table.values[row] == stored[key.tobytes()] or table.size == capacity
        query = rng.normal(size=dim)
        rows, sq = table.knn(query, k)
        want = _brute_knn(live, query, k)
        assert rows.tolist() == want.tolist()
        assert np.allclose(sq, ((live[want] - query) ** 2).sum(axis=1))


def test_agent_values_are_hit_or_knn_mean_or_fallback():
    box = spaces.Box(-10.0, 10.0, shape=(3,), dtype=np.float64)
    agent = MFECAgent(box, spaces.Discrete(2), k=3, obs_scale=None, fallback=77.0, seed=0)
    rng = np.random.default_rng(1)
    keys = rng.normal(size=(30, 3))
    for i, key in enumerate(keys):
        agent.tables[0].write(key, float(i), i + 1)
    q = agent.values_of(keys[4])
    assert q[0] == 4.0 and q[1] == 77.0  # exact hit; empty table
    x = rng.normal(size=3)
    nearest = _brute_knn(keys, x, 3)
    assert np.isclose(agent.values_of(x)[0], np.mean(nearest.astype(float)))


def test_episode_end_writes_discounted_returns_by_max():
    box = spaces.Box(-10.0, 10.0, shape=(1,), dtype=np.float64)
    agent = MFECAgent(box, spaces.Discrete(2), gamma=0.5, epsilon=0.0, obs_scale=None, seed=0)
    obs = [np.array([float(v)]) for v in range(4)]
    agent.begin_episode(obs[0])
    for t in (1, 2, 3):
        agent.step(obs[t], 1.0, t == 3, False, executed_action=0)
    table = agent.tables[0]
    assert [table.values[table.lookup(o)] for o in obs[:3]] == [1.75, 1.5, 1.0]
    agent.begin_episode(obs[0])  # a worse return does not lower the stored best
    agent.step(obs[1], 0.0, True, False, executed_action=0)
    assert table.values[table.lookup(obs[0])] == 1.75


@pytest.mark.parametrize("truncation", ["bootstrap", "terminal"])
@pytest.mark.parametrize("terminated, truncated", [(False, True), (True, False), (True, True)])
def test_a_time_limit_bootstraps_the_last_return_from_the_filled_tables(truncation, terminated, truncated):
    box = spaces.Box(-20.0, 20.0, shape=(1,), dtype=np.float64)
    agent = MFECAgent(box, spaces.Discrete(2), gamma=0.5, epsilon=0.0, obs_scale=None, fallback=1000.0,
                      truncation=truncation, seed=0)
    agent.tables[0].write(np.array([10.0]), 8.0, 1)  # the cut state's value: 8 by action 0; action 1's table is empty
    agent.begin_episode(np.array([0.0]))
    agent.step(np.array([10.0]), 1.0, terminated, truncated, executed_action=0)
    written = agent.tables[0].values[agent.tables[0].lookup(np.array([0.0]))]
    cut = truncated and not terminated and truncation == "bootstrap"
    assert written == (1.0 + 0.5 * 8.0 if cut else 1.0)  # the empty table's fallback (1000) is not a return


def test_the_first_cut_episode_bootstraps_from_zero_and_bad_truncation_raises():
    box = spaces.Box(-20.0, 20.0, shape=(1,), dtype=np.float64)
    agent = MFECAgent(box, spaces.Discrete(2), gamma=0.5, epsilon=0.0, obs_scale=None, seed=0)
    agent.begin_episode(np.array([0.0]))
    agent.step(np.array([1.0]), -1.0, False, True, executed_action=1)
    assert agent.tables[1].values[0] == -1.0 and agent.tables[0].size == 0
    with pytest.raises(ConfigError, match="truncation must be one of"):
        MFECAgent(box, spaces.Discrete(2), truncation="cut")


def test_full_table_evicts_the_least_recently_used():
    table = ECTable(1, 3)
    for clock, v in enumerate((0.0, 1.0, 2.0), start=1):
        table.write(np.array([v]), v, clock)
    table.last_used[table.lookup(np.array([0.0]))] = 10  # 0.0 read recently; 1.0 is now the oldest
    table.write(np.array([5.0]), 5.0, 11)
    assert table.lookup(np.array([1.0])) is None
    assert {float(k[0]) for k in table.keys[: table.size]} == {0.0, 2.0, 5.0}


def test_wide_observations_are_randomly_projected_and_the_agent_pickles():
    wide = spaces.Box(-1.0, 1.0, shape=(100,), dtype=np.float64)
    agent = MFECAgent(wide, spaces.Discrete(3), projection_dim=8, seed=4)
    rng = np.random.default_rng(0)
    obs = rng.uniform(-1, 1, size=100)
    agent.begin_episode(obs)
    for _ in range(20):
        agent.step(rng.uniform(-1, 1, size=100), 1.0, False, False)
    agent.step(obs, 1.0, True, False)
    assert agent.tables[0].dim == 8 and agent.embed(obs).shape == (8,)
    restored = pickle.loads(pickle.dumps(agent))
    probe = rng.uniform(-1, 1, size=100)
    assert np.array_equal(restored.values_of(restored.embed(probe)), agent.values_of(agent.embed(probe)))


@pytest.mark.parametrize("params, match", [({"k": 0}, "k must"), ({"capacity": 0}, "capacity"),
                                           ({"fallback": float("nan")}, "fallback"), ({"gamma": 2.0}, "gamma")])
def test_bad_mfec_parameters_raise(params, match):
    with pytest.raises(ConfigError, match=match):
        MFECAgent(spaces.Box(-1.0, 1.0, shape=(2,)), spaces.Discrete(2), **params)


def _train_and_eval(agent, env_id, steps, seed, episodes=10):
    env = gymnasium.make(env_id)
    obs, _ = env.reset(seed=seed)
    action = agent.begin_episode(obs)
    for _ in range(steps):
        obs, r, term, trunc, _ = env.step(action)
        action = agent.step(obs, r, term, trunc)
        if term or trunc:
            obs, _ = env.reset()
            action = agent.begin_episode(obs)
    player, returns = agent.frozen_copy(), []
    for k in range(episodes):
        obs, _ = env.reset(seed=seed + 1_000_000 + k)
        action, total, done = player.begin_episode(obs), 0.0, False
        while not done:
            obs, r, term, trunc, _ = env.step(action)
            total += r
            done = term or trunc
            action = player.step(obs, r, term, trunc)
        returns.append(total)
    return float(np.mean(returns))


def _cli_preset(*overrides):
    from hydra import compose, initialize_config_module
    from hydra.core.global_hydra import GlobalHydra

    GlobalHydra.instance().clear()
    try:
        with initialize_config_module("ibrl.conf", version_base="1.3"):
            return compose("config", overrides=["env=gym", "env.id=CartPole-v1", "agent=mfec", "arbiter=none",
                                                *overrides])
    finally:
        GlobalHydra.instance().clear()


def test_the_cli_preset_uses_the_raw_observation_and_21_neighbours():
    # chosen on CartPole seeds 100-119 (docs/results/continuous/README.md); one source: the class's signature
    agent = _cli_preset().agent
    assert agent._target_ == "ibrl.agents.MFECAgent" and agent.k == 21 and agent.obs_scale is None
    assert _cli_preset("agent.k=5").agent.k == 5


@pytest.mark.slow
def test_mfec_learns_cartpole_with_its_defaults_from_the_cli_preset():
    from hydra.utils import instantiate

    env = gymnasium.make("CartPole-v1")
    agent = instantiate(_cli_preset().agent, observation_space=env.observation_space,
                        action_space=env.action_space, seed=101)
    # measured 208.6 with this seed (8k steps); k = 11 on robustly scaled features gave 98.3, random play about 22
    assert _train_and_eval(agent, "CartPole-v1", 8_000, seed=101) > 140.0
    python_api = make_agent("mfec", env.observation_space, env.action_space, seed=101)
    assert (python_api.k, python_api.obs_scale) == (agent.k, agent.obs_scale)  # the Python API has the same defaults


def test_an_agent_saved_before_the_truncation_option_goes_on_with_the_rule_it_ran():
    box = spaces.Box(-20.0, 20.0, shape=(1,), dtype=np.float64)
    agent = MFECAgent(box, spaces.Discrete(2), gamma=0.5, epsilon=0.0, obs_scale=None, seed=0)
    agent.tables[0].write(np.array([10.0]), 8.0, 1)
    old = pickle.loads(pickle.dumps(agent))
    del old.__dict__["truncation"]  # what a state file written before the option holds
    assert old.truncation == "terminal" and old.get_params()["truncation"] == "terminal"
    old.begin_episode(np.array([0.0]))
    old.step(np.array([10.0]), 1.0, False, True, executed_action=0)  # a cut: the old rule wrote the reward alone
    assert old.tables[0].values[old.tables[0].lookup(np.array([0.0]))] == 1.0
    assert agent.truncation == "bootstrap"


def test_held_exploration_plays_runs_of_random_actions_and_is_plain_epsilon_greedy_at_one():
    box = spaces.Box(-10.0, 10.0, shape=(1,), dtype=np.float64)
    rng = np.random.default_rng(0)
    obs = [np.array([v]) for v in rng.normal(size=400)]

    def actions(**params):
        agent = MFECAgent(box, spaces.Discrete(3), obs_scale=None, seed=5, **params)
        agent.tables[0].write(np.array([0.0]), 5.0, 1)  # action 0 is the greedy choice everywhere
        for a in (1, 2):
            agent.tables[a].write(np.array([0.0]), 1.0, 1)
        agent.learning = False
        played = [agent.begin_episode(obs[0])]
        played += [agent.step(o, 0.0, False, False) for o in obs[1:]]
        return played

    def reference(epsilon, hold, seed=5):  # the definition, drawn from the same generator as the agent's policy
        gen, played, left, action = np.random.default_rng(seed), [], 0, 0
        for _ in obs:
            if left > 0:
                left -= 1
            elif gen.random() < epsilon:
                action, left = int(gen.integers(3)), int(gen.integers(1, 2 * hold)) - 1
            else:
                action = 0
            played.append(action)
        return played

    held = actions(epsilon=1.0, explore_hold=3)
    assert held == reference(1.0, 3) and set(held) == {0, 1, 2}
    assert actions(epsilon=0.2, explore_hold=4) == reference(0.2, 4)
    assert actions(epsilon=0.0, explore_hold=3) == [0] * len(obs)  # no exploration: greedy
    # explore_hold=1 is the policy's own epsilon-greedy, draw for draw
    assert actions(epsilon=0.3) == actions(epsilon=0.3, explore_hold=1)
    with pytest.raises(ConfigError, match="explore_hold"):
        MFECAgent(box, spaces.Discrete(3), explore_hold=0)
    old = MFECAgent(box, spaces.Discrete(3), seed=0)
    del old.__dict__["explore_hold"]  # a state file written before the option
    assert old.explore_hold == 1
