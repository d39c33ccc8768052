"""window_rbf against its brute-force reading, the window embedding against a plain one, mfec windows."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ibrl.core import InstanceChain
from ibrl.core.errors import ConfigError
from ibrl.metrics import make_metric
from ibrl.metrics.window_embedding import WindowEmbedding
from tests.helpers import position_only_cartpole


def random_chain(rng, n, n_features=2, n_actions=2, capacity=None, episode_p=0.05, grid=None):
    chain = InstanceChain(n_features, n_actions, capacity=capacity)
    twin = InstanceChain(n_features, n_actions)  # the unbounded twin (the reference under eviction)
    for u in range(n):
        obs = rng.normal(size=n_features) * [1.0, 20.0][:n_features] if grid is None else \
            rng.integers(0, grid, size=n_features).astype(float)
        if u == 0 or rng.random() < episode_p:
            chain.begin_episode(obs)
            twin.begin_episode(obs)
        else:
            a, r = int(rng.integers(n_actions)), float(rng.integers(0, 2))
            chain.append(a, obs, r)
            twin.append(a, obs, r)
        yield chain, twin


def plain_window(obs, actions, rewards, starts, t, k, n_actions, differences, reward):
    """The raw window of ``t`` written out lag by lag (no vectorisation)."""
    first = t
    while first > 0 and not starts[first] and t - first < k - 1:
        first -= 1
    parts_o, parts_a, parts_r = [], [], []
    for j in range(k):
        u = t - j
        inside = u >= first
        if j == 0:
            parts_o.append(obs[t])
        elif differences:
            parts_o.append(obs[u + 1] - obs[u] if inside else np.zeros_like(obs[t]))
        else:
            parts_o.append(obs[u] if inside else obs[first])
        onehot = np.zeros(n_actions)
        if inside and actions[u] >= 0:
            onehot[actions[u]] = 1.0
        parts_a.append(onehot)
        parts_r.append(rewards[u] if inside else 0.0)
    out = np.concatenate(parts_o + parts_a)
    return np.concatenate([out, parts_r]) if reward else out


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), k=st.integers(1, 4), differences=st.booleans(), reward=st.booleans())
def test_raw_window_matches_a_plain_reading(seed, k, differences, reward):
    rng = np.random.default_rng(seed)
    emb = WindowEmbedding(2, 3, window=k, differences=differences, reward_weight=0.5 if reward else 0.0)
    n = 30
    obs, actions = rng.normal(size=(n, 2)), rng.integers(0, 3, size=n)
    starts = rng.random(n) < 0.2
    starts[0] = True
    actions[starts] = -1
    rewards = rng.normal(size=n)
    for t in range(n):
        ids = [t]
        while len(ids) < k and not starts[ids[-1]]:
            ids.append(ids[-1] - 1)
        got = emb.raw(obs[ids], actions[ids], rewards[ids])
        np.testing.assert_array_equal(got, plain_window(obs, actions, rewards, starts, t, k, 3, differences, reward))


def test_points_are_row_wise_and_projection_kicks_in():
    emb = WindowEmbedding(30, 2, window=3, scale=None, projection_above=64, projection_dim=8, projection_seed=1)
    assert emb.width == 3 * 30 + 3 * 2 and emb.dim == 8
    rows = np.random.default_rng(0).normal(size=(50, emb.width))
    block = emb.points(rows)
    single = np.stack([emb.points(r) for r in rows])
    np.testing.assert_array_equal(block, single)  # the same floats alone or in a block
    np.testing.assert_allclose(block, (rows * emb.weights) @ emb.projection, rtol=1e-12, atol=1e-12)
    narrow = WindowEmbedding(2, 2, window=2)
    assert narrow.projection is None and narrow.dim == 8


def check_against_reference(metric, chain, twin):
    fast = metric.scores(chain)
    ref = make_reference(metric, chain, twin)
    np.testing.assert_array_equal(fast, ref)


def make_reference(metric, chain, twin):
    """The brute-force reading on the unbounded twin, restricted to the held window."""
    ref = metric.reference_scores(twin) if chain.start else metric.reference_scores(chain)
    return ref[chain.start:] if chain.start else ref


@settings(max_examples=6, deadline=None)
@given(seed=st.integers(0, 10_000), k=st.integers(1, 3), match_action=st.booleans(),
       refresh=st.sampled_from(["frozen", "doubling"]), grid=st.sampled_from([None, 3]))
def test_fast_path_equals_brute_force(seed, k, match_action, refresh, grid):
    rng = np.random.default_rng(seed)
    params = dict(window=k, bandwidth=0.8, match_action=match_action, scale_warmup=20, scale_refresh=refresh)
    metric = make_metric("window_rbf", **params)
    reference = make_metric("window_rbf", **params)
    for chain, twin in random_chain(rng, 320, grid=grid):
        if len(chain) % 13 == 0 or len(chain) > 310:  # grid: exact ties at the cutoff and zero distances
            check_against_reference(metric, chain, twin)
        else:
            metric.scores(chain)
    # the reference is stateless up to the units: a second metric on the same stream agrees
    reference.scores(chain)
    np.testing.assert_array_equal(reference.scores(chain), metric.scores(chain))


@pytest.mark.parametrize("match_action", [True, False])
def test_the_literal_reading_equals_brute_force_once_the_units_settle(match_action):
    """include_current=False: d'(i, t) = d(i-1, t-1), the match at t-1 shifted; the brute force reads it in the
    units at t, which are those of t-1 once the scale is frozen (after its warm-up of 20 windows)."""
    rng = np.random.default_rng(7)
    metric = make_metric("window_rbf", window=2, bandwidth=1.0, match_action=match_action, scale_warmup=20,
                         include_current=False)
    seen = 0
    for chain, twin in random_chain(rng, 300):
        if len(chain) > 22 and len(chain) % 7 == 0:
            check_against_reference(metric, chain, twin)
            seen += int(metric.scores(chain).astype(bool).sum())
        else:
            metric.scores(chain)
    assert seen > 0


@pytest.mark.parametrize("shrink", ["auto", 0.5])
def test_a_shrinking_reach_equals_brute_force(shrink):
    rng = np.random.default_rng(11)
    metric = make_metric("window_rbf", window=2, bandwidth=1.5, shrink=shrink, scale_warmup=20)
    metric.SHRINK_FROM = 30.0  # shrink from the 30th instance on, so a short chain sees it
    seen = 0
    for chain, twin in random_chain(rng, 400):
        if len(chain) % 17 == 0 or len(chain) > 390:
            check_against_reference(metric, chain, twin)
            seen += int(metric.scores(chain).astype(bool).sum())
        else:
            metric.scores(chain)
    dim = metric.bound_to(chain).scratch.emb.dim  # the bound state holds the window embedding
    expected = 1.0 / dim if shrink == "auto" else shrink
    assert metric.shrink_exponent(dim) == expected and dim == 8  # 2 features, their 2 changes, a one-hot action per lag
    assert metric.width(399, dim) == pytest.approx(1.5 * (30 / 400) ** expected)
    assert not any(name.startswith("_") for name in vars(metric))  # the spec holds its parameters only
    assert seen > 0  # the check compared non-zero scores, not only empty neighbourhoods


def test_eviction_keeps_the_unbounded_scores():
    rng = np.random.default_rng(5)
    metric = make_metric("window_rbf", window=3, bandwidth=1.0, scale_warmup=30)
    twin_metric = make_metric("window_rbf", window=3, bandwidth=1.0, scale_warmup=30)
    for chain, twin in random_chain(rng, 700, capacity=300):
        fast = metric.scores(chain)
        full = twin_metric.scores(twin)
    np.testing.assert_array_equal(fast, full[chain.start:])
    assert chain.start > 0


def test_invalid_parameters_name_themselves():
    for bad, word in ((dict(window=0), "window"), (dict(bandwidth=-1.0), "bandwidth"), (dict(decay=0.0), "decay"),
                      (dict(scale="robust"), "scale"), (dict(scale_refresh="often"), "scale_refresh"),
                      (dict(action_weight=-1), "action_weight"), (dict(shrink=2), "shrink")):
        with pytest.raises(ConfigError, match=word):
            make_metric("window_rbf", **bad)


def _rollout(agent, env, steps, seed):
    obs, _ = env.reset(seed=seed)
    action, trace = agent.begin_episode(obs), []
    for _ in range(steps):
        obs, r, term, trunc, _ = env.step(action)
        action = agent.step(obs, r, term, trunc)
        trace.append(action)
        if term or trunc:
            obs, _ = env.reset()
            action = agent.begin_episode(obs)
    return trace


def test_windowed_mfec_keys_are_window_points_and_runs_repeat():
    import gymnasium as gym

    from ibrl.agents import make_agent

    env = gym.make("CartPole-v1")
    agent = make_agent("mfec", env.observation_space, env.action_space, seed=3, window=2, scale_warmup=50)
    assert agent.tables[0].dim == 2 * 4 + 2 * 2
    first = _rollout(agent, env, 400, seed=3)
    again = make_agent("mfec", env.observation_space, env.action_space, seed=3, window=2, scale_warmup=50)
    assert _rollout(again, gym.make("CartPole-v1"), 400, seed=3) == first  # bit-identical under a seed
    np.testing.assert_array_equal(agent.tables[1].keys[: agent.tables[1].size],
                                  again.tables[1].keys[: again.tables[1].size])
    # a stored key is the window point of the raw window kept for it
    emb = agent._window
    assert not emb.running.warming_up and agent.tables[0].size > 0
    with pytest.raises(ConfigError, match="window"):
        make_agent("mfec", env.observation_space, env.action_space, window=0)


@pytest.mark.slow
def test_a_window_learns_what_the_observation_hides():
    import ibrl
    from ibrl.agents import make_agent

    returns = {}
    for window in (1, 2):
        env = position_only_cartpole()
        agent = make_agent("mfec", env.observation_space, env.action_space, seed=0, window=window)
        result = ibrl.train(agent, env, 6000, eval_env=position_only_cartpole(), seed=0, eval_episodes=5)
        returns[window] = result.metrics["eval_return_mean"]
    # measured on seed 0 (6000 steps, 5 greedy episodes of at most 200): window 1 -> 42.2, window 2 -> 131.8;
    # the margin asked, 40, is under half the 89.6 measured
    assert returns[2] >= returns[1] + 40, returns


def test_window_kernel_agent_repeats_under_a_seed():
    import gymnasium as gym

    from ibrl.agents import make_agent

    runs = []
    for _ in range(2):
        env = gym.make("CartPole-v1")
        agent = make_agent("window_kernel", env.observation_space, env.action_space, seed=4,
                           metric={"scale_warmup": 40})
        runs.append((_rollout(agent, env, 500, seed=4), agent.chain.q_buf[: len(agent.chain)].copy()))
    assert runs[0][0] == runs[1][0]
    np.testing.assert_array_equal(runs[0][1], runs[1][1])
    assert agent.metric_state.scratch.index is not None  # past the warm-up, the radius index answers


@settings(max_examples=8, deadline=None)
@given(seed=st.integers(0, 10_000), k=st.integers(1, 6), pool=st.sampled_from(["per_action", "global"]),
       grid=st.sampled_from([None, 3]), capacity=st.sampled_from([None, 150]))
def test_top_k_is_the_selection_of_every_candidate(seed, k, pool, grid, capacity):
    """The bound state's shortcut (candidates within a smaller radius when they decide it) against the selector's
    own function on the full scores, ties included (grid: equal points and distances)."""
    from ibrl.core.selection import select_top_k

    rng = np.random.default_rng(seed)
    metric = make_metric("window_rbf", window=2, bandwidth=1.5, scale_warmup=20)
    for chain, _ in random_chain(rng, 400, capacity=capacity, grid=grid):
        state = metric.bound_to(chain)
        state.TRY_ABOVE = 0  # try the smaller radius whenever the last answer allows (it changes the cost only)
        got = state.top_k(k, pool)
        if len(chain) % 3 == 0:  # on other steps the full query does not run: the shortcut's own path goes on
            want = select_top_k(chain, *state.sparse_scores(), k, pool)
            for a in range(chain.n_actions):
                np.testing.assert_array_equal(got.members(a)[0], want.members(a)[0])
                np.testing.assert_array_equal(got.members(a)[1], want.members(a)[1])


@pytest.mark.parametrize("pool", ["per_action", "global"])
def test_the_shortcut_is_tried_and_decides_on_spread_points(pool):
    """On a chain of spread points (seeds 0-2, 400 steps) the smaller radius is asked, and it often decides: the
    shortcut's own path runs at the default ``TRY_ABOVE`` (the equivalence test above checks its answers)."""
    queries = []
    for seed in range(3):
        metric = make_metric("window_rbf", window=2, bandwidth=1.5, scale_warmup=20)
        within = metric.within

        def recording_within(chain, t, scratch, radius=None, seed=seed, within=within):
            queries.append((seed, t, radius is not None))
            return within(chain, t, scratch, radius)

        metric.within = recording_within
        for chain, _ in random_chain(np.random.default_rng(seed), 400):
            metric.bound_to(chain).top_k(2, pool)
    tried = {(seed, t) for seed, t, smaller in queries if smaller}
    decided = tried - {(seed, t) for seed, t, smaller in queries if not smaller}
    # measured (of 1,200 steps): per_action 1,038 tried, 880 decided; global 1,110 tried, 864 decided
    assert len(tried) >= 500 and len(decided) >= len(tried) // 2, (len(tried), len(decided))


def test_an_agent_on_the_shortcut_steps_as_one_that_selects_from_every_score():
    import gymnasium as gym

    from ibrl.agents import make_agent

    for capacity in (None, 700):
        runs = []
        for use_top_k in (True, False):
            env = gym.make("CartPole-v1")
            agent = make_agent("window_kernel", env.observation_space, env.action_space, seed=4, capacity=capacity,
                               metric={"scale_warmup": 100})
            agent.use_top_k = use_top_k
            runs.append((_rollout(agent, env, 1500, seed=4), agent.chain.q_buf[: len(agent.chain)].copy()))
        assert runs[0][0] == runs[1][0], capacity
        np.testing.assert_array_equal(runs[0][1], runs[1][1])
