"""Agents on tiny problems with hidden state, with fixed seeds and measured outcomes."""

import gymnasium as gym
import numpy as np
import pytest

from ibrl.agents import (
    EpsilonGreedy, InstanceAgent, NSMUpdate, QUpdate, TopKSelector, UniformMean, WNNMUpdate, WeightedMean,
    make_agent, top_k,
)
from ibrl.core import ConfigError, InvalidInstanceError, ObservationError
from ibrl.metrics import NSMMetric
from tests.helpers import CueCorridor, run_episodes


def greedy_success(agent, n=200, seed=10_000):
    frozen = agent.frozen_copy()
    return float(np.mean(run_episodes(frozen, CueCorridor(), n, seed=seed)))


@pytest.mark.parametrize("name", ["nsm", "wnnm", "window_q"])
def test_memory_agents_solve_the_aliased_junction(name):
    env = CueCorridor()
    params = {"k": 2} if name == "window_q" else {}
    agent = make_agent(name, env.observation_space, env.action_space, seed=1, **params)
    run_episodes(agent, env, 400, seed=0)
    assert greedy_success(agent) >= 0.95


def test_tabular_q_cannot_beat_chance_at_the_junction():
    env = CueCorridor()
    agent = make_agent("tabular_q", env.observation_space, env.action_space, seed=1)
    run_episodes(agent, env, 400, seed=0)
    rate = greedy_success(agent)
    assert 0.35 <= rate <= 0.65  # the junction looks the same whatever the cue: a coin flip at best


def test_random_agent_is_at_chance():
    env = CueCorridor()
    agent = make_agent("random", env.observation_space, env.action_space, seed=1)
    assert 0.35 <= np.mean(run_episodes(agent, env, 300)) <= 0.65


@pytest.mark.parametrize("name", ["nsm", "wnnm", "kernel", "tabular_q", "window_q", "random"])
def test_same_seed_same_actions_and_values(name):
    def run(seed):
        env = CueCorridor()
        agent = make_agent(name, env.observation_space, env.action_space, seed=seed)
        actions = []
        run_episodes(agent, env, 60, actions=actions)
        values = agent.chain.q() if hasattr(agent, "chain") else np.array([v for _, v in sorted(getattr(agent, "table", {}).items())])
        return actions, values

    a1, q1 = run(7)
    a2, q2 = run(7)
    a3, _ = run(8)
    assert a1 == a2
    np.testing.assert_array_equal(q1, q2)
    assert a1 != a3  # the seed matters


def test_executed_action_is_recorded_not_the_proposal():
    env = CueCorridor()
    agent = make_agent("nsm", env.observation_space, env.action_space, seed=0)
    obs, _ = env.reset(seed=0)
    proposed = agent.begin_episode(obs)
    substitute = 1 - proposed
    obs, r, term, trunc, _ = env.step(substitute)
    agent.step(obs, r, term, trunc, executed_action=substitute)
    assert agent.chain.get(agent.chain.newest).action == substitute
    with pytest.raises(InvalidInstanceError, match="outside 0..1"):
        agent.step(obs, 0.0, False, False, executed_action=5)


@pytest.mark.parametrize("obs, reward, error", [
    (np.array([1, 0]), float("nan"), "reward must be finite"),
    (np.array([1, 0]), float("-inf"), "reward must be finite"),
    (np.array([2, 0]), 0.0, "outside the space"),
    (np.array([1, 0, 0]), 0.0, "expected shape"),
])
def test_bad_steps_raise_and_leave_the_chain_unchanged(obs, reward, error):
    env = CueCorridor()
    agent = make_agent("wnnm", env.observation_space, env.action_space, seed=0)
    o, _ = env.reset(seed=0)
    agent.begin_episode(o)
    n = len(agent.chain)
    with pytest.raises((InvalidInstanceError, ObservationError), match=error):
        agent.step(obs, reward, False, False)
    assert len(agent.chain) == n


def test_wnnm_update_moves_neighbours_towards_the_current_target():
    env = CueCorridor()
    agent = InstanceAgent(env.observation_space, env.action_space, NSMMetric(match_reward=False),
                          TopKSelector(k=4), WeightedMean(), WNNMUpdate(alpha=0.5, gamma=0.0), EpsilonGreedy(0.0), seed=0)
    for ep in range(3):  # three identical episodes: cue 1, action 0, reward 1
        agent.begin_episode(np.array([0, 1]))
        agent.step(np.array([1, 0]), 0.0, False, False, executed_action=0)
        agent.step(np.array([1, 0]), 1.0, True, False, executed_action=0)
    q = {i: agent.chain.get(i).q[0] for i in (1, 2, 4, 5)}
    # Worked by hand (ids: 0,3,6 episode starts; 1,4,7 junctions; 2,5,8 rewarded ends).
    # At id 5 the neighbours found at id 4 were {1: d=2, 2: d=1}; with 'max' weights and target 1:
    #   Q[1] = 0 + 0.5*1*(1-0) = 0.5,  Q[2] = 0 + 0.5*0.5*(1-0) = 0.25.
    # At id 8 the neighbours found at id 7 were {1: 2, 2: 1, 4: 2, 5: 1}:
    #   Q[1] = 0.5 + 0.5*(1-0.5) = 0.75, Q[2] = 0.25 + 0.25*0.75 = 0.4375, Q[4] = 0.5, Q[5] = 0.25.
    assert q == pytest.approx({1: 0.75, 2: 0.4375, 4: 0.5, 5: 0.25})


def test_raw_weights_warn_when_alpha_d_exceeds_one():
    env = CueCorridor()
    agent = InstanceAgent(env.observation_space, env.action_space, NSMMetric(match_reward=False),
                          TopKSelector(k=4), WeightedMean(), WNNMUpdate(alpha=0.9, weights="raw"), EpsilonGreedy(0.0), seed=0)
    with pytest.warns(RuntimeWarning, match="overshoots"):
        run_episodes(agent, env, 20)


@pytest.mark.parametrize("part, message", [
    ({"update": WNNMUpdate(alpha=0.0)}, r"alpha must be in \(0, 1\]"),
    ({"update": WNNMUpdate(alpha=1.5)}, r"alpha must be in \(0, 1\]"),
    ({"update": NSMUpdate(gamma=1.1)}, r"gamma must be in \[0, 1\]"),
    ({"update": QUpdate(gamma=-0.1)}, r"gamma must be in \[0, 1\]"),
    ({"selector": TopKSelector(k=-1)}, "k must be an integer >= 1"),
    ({"selector": TopKSelector(pool="everything")}, "pool must be"),
    ({"policy": EpsilonGreedy(epsilon=2.0)}, "epsilon"),
    ({"update": WNNMUpdate(weights="median")}, "weights must be"),
])
def test_out_of_range_parameters_fail_at_construction(part, message):
    env = CueCorridor()
    kw = dict(metric=NSMMetric(), selector=TopKSelector(), estimator=UniformMean(), update=NSMUpdate(), policy=EpsilonGreedy())
    kw.update(part)
    with pytest.raises(ConfigError, match=message):
        InstanceAgent(env.observation_space, env.action_space, **kw)


def test_continuous_actions_are_refused():
    with pytest.raises(ConfigError, match="Discrete action spaces"):
        make_agent("nsm", gym.spaces.Discrete(2), gym.spaces.Box(0, 1, (1,)))


def test_top_k_prefers_high_scores_then_recency():
    scores = np.array([1.0, 3.0, 3.0, 2.0, 3.0, 1.0])
    assert sorted(top_k(scores, 2).tolist()) == [2, 4]
    assert sorted(top_k(scores, 4).tolist()) == [1, 2, 3, 4]
    rng = np.random.default_rng(0)
    big = rng.integers(0, 4, 3000).astype(float)  # exercises the partition path
    chosen = top_k(big, 9)
    best = sorted(range(3000), key=lambda i: (big[i], i))[-9:]
    assert sorted(chosen.tolist()) == sorted(best)


def test_per_action_pools_vote_with_their_next_action():
    env = CueCorridor()
    agent = make_agent("nsm", env.observation_space, env.action_space, seed=0)
    run_episodes(agent, env, 30)
    chain = agent.chain
    pos, scores = agent.metric.sparse_scores(chain)
    nb = agent.selector.select(chain, pos, scores)
    for a in range(2):
        for i in nb.ids[a].tolist():
            assert chain.get(i + 1).action == a
        assert len(nb.ids[a]) <= 8


def test_frozen_copy_leaves_the_agent_untouched():
    env = CueCorridor()
    agent = make_agent("wnnm", env.observation_space, env.action_space, seed=0)
    run_episodes(agent, env, 50)
    before = agent.chain.q().copy(), len(agent.chain)
    greedy_success(agent, n=20)
    np.testing.assert_array_equal(agent.chain.q(), before[0])
    assert len(agent.chain) == before[1]


@pytest.mark.parametrize("name", ["nsm", "wnnm", "kernel"])
def test_a_clone_shares_nothing_with_its_original(name):
    """scikit-learn's clone: parameters deep-cloned, no state; stepping the clone leaves the original's actions unchanged."""
    env = CueCorridor()
    original = make_agent(name, env.observation_space, env.action_space, seed=3)
    clone = original.clone()
    for part in ("metric", "selector", "estimator", "update", "policy", "observation_space"):
        assert getattr(clone, part) is not getattr(original, part), part
    assert repr(clone) == repr(original)
    run_episodes(clone, env, 40)  # the clone learns and draws from its own generator
    assert len(original.chain) == 0
    played, fresh_played = [], []
    run_episodes(original, CueCorridor(), 40, actions=played)
    run_episodes(make_agent(name, env.observation_space, env.action_space, seed=3), CueCorridor(), 40,
                 actions=fresh_played)
    assert played == fresh_played
    # and a clone of a trained agent starts unfitted, acting as a fresh agent with the same seed
    again = []
    run_episodes(original.clone(), CueCorridor(), 40, actions=again)
    assert again == fresh_played


@pytest.mark.parametrize("name", ["nsm", "wnnm", "kernel", "window_kernel"])
def test_one_metric_spec_serves_two_agents_as_two_copies_would(name):
    """A metric holds its parameters only (its running state is each agent's bound state), so two agents
    stepping in turn with the same metric object act exactly as with a metric each."""
    env = CueCorridor()
    def make(metric=None):
        agent = make_agent(name, env.observation_space, env.action_space, seed=3)
        return agent if metric is None else type(agent)(**{**agent.get_params(), "metric": metric})

    first = make()
    shared = (first, make(first.metric))
    separate = (make(), make())
    assert shared[1].metric is shared[0].metric and shared[0].metric_state is not shared[1].metric_state
    params_before = shared[0].metric.get_params()
    for agents in (shared, separate):
        envs = [CueCorridor(), CueCorridor()]
        obs = [e.reset(seed=7 + j)[0] for j, e in enumerate(envs)]
        actions = [a.begin_episode(o) for a, o in zip(agents, obs)]
        played = []
        for _ in range(150):  # the two agents step in turn
            for j, (agent, e) in enumerate(zip(agents, envs)):
                o, r, term, trunc, _ = e.step(actions[j])
                actions[j] = agent.step(o, r, term, trunc)
                if term or trunc:
                    actions[j] = agent.begin_episode(e.reset()[0])
                played.append((actions[j], agent.action_values().tolist()))
        agents[0].played = played
    assert shared[0].played == separate[0].played
    assert shared[0].metric.get_params() == params_before


def test_memory_per_instance_is_under_100_bytes():
    """Chain columns plus the metric's numpy state, measured when the chain's buffers are full."""
    space = gym.spaces.MultiDiscrete([6, 4, 4, 4, 4, 4, 4, 4, 4, 4])
    from ibrl.core import mark_global_features
    mark_global_features(space, (0, 1))
    for name in ("nsm", "wnnm"):
        agent = make_agent(name, space, gym.spaces.Discrete(3), seed=0)
        rng = np.random.default_rng(0)
        agent.begin_episode(space.sample())
        while len(agent.chain) < 2**14:
            agent.step(rng.integers(0, [6, 4, 2, 2, 2, 2, 2, 2, 2, 2]), 0.0, False, False)
        assert agent.chain.physical_size == len(agent.chain)
        assert agent.chain.nbytes() / len(agent.chain) <= 50
        per_instance = agent.nbytes() / len(agent.chain)
        assert per_instance <= 100, (name, per_instance)


@pytest.mark.parametrize("name", ["wnnm", "tabular_q"])
def test_learn_from_suppressed_moves_the_vetoed_action_towards_the_penalty(name):
    env = CueCorridor()
    agent = make_agent(name, env.observation_space, env.action_space, seed=0)
    run_episodes(agent, env, 30)

    def value_of(action):
        if name == "tabular_q":
            return agent.table[agent._previous_key][action]
        nb = agent._previous
        return float(agent.chain.q_buf[nb.ids[action], action].sum()) if len(nb.ids[action]) else None

    obs, _ = env.reset(seed=99)
    proposal = agent.begin_episode(obs)
    vetoed, executed = proposal, 1 - proposal
    obs, r, term, trunc, _ = env.step(executed)
    agent.step(obs, r, term, trunc, executed_action=executed)
    before = value_of(vetoed)
    agent.learn_from_suppressed(vetoed, -5.0)
    after = value_of(vetoed)
    assert before is not None and after < before


@pytest.mark.parametrize("n", [5, 20, 60, 700])
def test_per_action_selection_small_and_large_paths_agree_with_brute_force(n):
    from ibrl.core import InstanceChain
    rng = np.random.default_rng(n)
    chain = InstanceChain(1, 3)
    chain.begin_episode([0.0])
    for t in range(n + 1):
        if rng.random() < 0.1:
            chain.begin_episode([0.0])
        else:
            chain.append(int(rng.integers(3)), [0.0], 0.0)
    positions = np.sort(rng.choice(len(chain) - 1, size=min(n, len(chain) - 1), replace=False)).astype(np.int64)
    scores = rng.integers(1, 4, positions.shape[0]).astype(float)
    nb = TopKSelector(k=4, pool="per_action").select(chain, positions, scores)
    for a in range(3):
        pool = [(s, p) for p, s in zip(positions.tolist(), scores.tolist()) if chain.get(p + 1).action == a]
        want = sorted(pool)[-4:]
        assert sorted(zip(nb.scores[a].tolist(), nb.ids[a].tolist())) == want


@pytest.mark.parametrize("n_voters", [3, 8, 20])
@pytest.mark.parametrize("seed", range(5))
def test_nsm_update_is_simultaneous_on_both_paths(n_voters, seed, monkeypatch):
    """Every voter moves towards ``r_{i+1} + γ max Q[i+1]`` read *before* any voter moved.

    Voters ``i`` and ``i+1`` can both vote for the same action (a run of equal
    actions); then the order of a sequential loop would leak one voter's new
    value into the other's target.  The Python path (few voters) and the
    numpy path (many) must give the same values, equal to this reference.
    """
    from ibrl.agents import updates
    from ibrl.core import InstanceChain
    from ibrl.core.protocols import Neighbourhood

    rng = np.random.default_rng(seed)
    chain = InstanceChain(1, 2)
    chain.begin_episode([0.0])
    for _ in range(60):
        if rng.random() < 0.1:
            chain.mark_terminal()
            chain.begin_episode([0.0])
        else:
            chain.append(0, [0.0], float(rng.normal()))  # one action: consecutive ids all vote for it
    chain.q_buf[: chain.end] = rng.normal(size=(chain.end, 2))
    voters = [i for i in range(len(chain) - 1) if chain.get(i + 1).action == 0]
    # neighbours come ordered by score, not by id: a later id can come first
    ids = rng.permutation(rng.choice(voters, size=n_voters, replace=False)).astype(np.int64)
    assert np.any(np.diff(np.sort(ids)) == 1) or n_voters < 8  # the case this test is about
    nb = Neighbourhood((ids, ids), (np.ones(n_voters), np.ones(n_voters)), False)
    before = chain.q_buf.copy()
    rule = updates.NSMUpdate(beta=0.3, gamma=0.8)
    want = before.copy()
    for i in ids.tolist():
        succ = i + 1
        bootstrap = 0.0 if chain.terminal_buf[succ] else before[succ].max()
        want[i, 0] = 0.7 * before[i, 0] + 0.3 * (chain.rewards_buf[succ] + 0.8 * bootstrap)
    rule.update(chain, nb, 0, 0.0, np.zeros(2), False)
    np.testing.assert_allclose(chain.q_buf, want, rtol=0, atol=1e-12)


@pytest.mark.parametrize("estimator", [WeightedMean(fallback="max_seen"), UniformMean(fallback="max_seen")],
                         ids=["weighted", "uniform"])
def test_max_seen_fallback_is_the_largest_estimate_made_so_far(estimator):
    from ibrl.core.chain import InstanceChain
    from ibrl.core.protocols import Neighbourhood

    chain = InstanceChain(1, 2)
    chain.begin_episode([0.0])
    for t in range(3):
        chain.append(t % 2, [float(t)], 0.0)
    chain.q_buf[:4] = [[-5.0, -3.0], [-2.0, -7.0], [-4.0, -1.0], [0.0, 0.0]]
    empty = np.empty(0, dtype=np.int64)

    def estimate(ids0, ids1):
        ids = (np.array(ids0, dtype=np.int64), np.array(ids1, dtype=np.int64))
        return estimator.estimate(chain, Neighbourhood(ids, tuple(np.ones(len(i)) for i in ids), pooled=False)).tolist()

    assert estimate([], []) == [0.0, 0.0]  # before any estimate from neighbours: 0
    assert estimate([0, 1], []) == [-3.5, 0.0]  # no estimate above 0 yet
    chain.q_buf[1, 0] = 6.0
    assert estimate([1], []) == [6.0, 0.0]  # the fallback is read before this estimate counts
    assert estimate([0], [2]) == [-5.0, -1.0]
    assert estimate([], empty) == [6.0, 6.0]  # it never falls back down
    with pytest.raises(ConfigError, match="max_seen"):
        WeightedMean(fallback="largest").validate()


def test_an_evaluation_leaves_a_stateful_estimator_alone():
    """fallback="max_seen" keeps running state; a rollout estimates with its own copy, so training continues as without it."""
    import ibrl
    from ibrl.agents import make_agent

    def trained(evaluate_between: bool):
        env = gym.make("CartPole-v1")
        agent = make_agent("kernel", env.observation_space, env.action_space, seed=3)
        agent.estimator.fallback = "max_seen"
        ibrl.train(agent, env, 300, seed=3)
        before = agent.estimator.fallback_value()
        if evaluate_between:
            ibrl.evaluate(agent, gym.make("CartPole-v1"), 2, seed=50)
            assert agent.estimator.fallback_value() == before
        ibrl.train(agent, env, 200, seed=4)
        return agent.chain.q_buf[: len(agent.chain)].copy(), agent.estimator.fallback_value()

    (q_plain, seen_plain), (q_eval, seen_eval) = trained(False), trained(True)
    assert seen_plain > 0 and seen_eval == seen_plain
    assert np.array_equal(q_plain, q_eval)
