"""Credit assignment along the chain: wnnm_replay and wnnm_lambda against brute-force references."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import ibrl.envs  # noqa: F401  (registers the .POMDP problems)
from ibrl.agents import InstanceAgent, UpdateRuleBase, WNNMLambdaUpdate, WNNMReplayUpdate, WNNMUpdate, make_agent
from ibrl.agents.updates import NSMUpdate, QUpdate
from ibrl.core import ConfigError, InstanceChain, Neighbourhood
from ibrl.core.protocols import bind_update
from tests.helpers import CueCorridor, run_episodes

N_ACTIONS = 3


# ------------------------------------------------------------- a synthetic episode


def synthetic_episode(seed: int, pooled: bool, history: int = 15, capacity=None):
    """A chain holding a finished episode of ``history`` instances with random values, and the generator.

    :func:`drive` then feeds a new episode; its neighbourhoods are drawn from the instances held at
    each step, so every neighbour is held when it is used online.
    """
    rng = np.random.default_rng(seed)
    chain = InstanceChain(1, N_ACTIONS, capacity=capacity)
    chain.begin_episode([0.0])
    for _ in range(history - 1):
        chain.append(int(rng.integers(N_ACTIONS)), [0.0], float(rng.normal()))
    chain.q_buf[:] = rng.normal(size=chain.q_buf.shape)
    return chain, rng


def random_neighbourhood(chain, rng, pooled: bool, k: int = 4) -> Neighbourhood:
    # candidates: held instances before the newest, kept clear of the oldest (evicted by the next append)
    low = chain.start + 1 if chain.capacity is not None else chain.start
    pool = np.arange(low, chain.newest)
    if pool.shape[0] == 0:
        empty = (np.empty(0, np.int64),) * N_ACTIONS
        return Neighbourhood(empty, (np.empty(0),) * N_ACTIONS, pooled)
    if pooled:
        ids = rng.choice(pool, size=min(k, pool.shape[0]), replace=False).astype(np.int64)
        scores = rng.uniform(0.5, 6.0, size=ids.shape[0])
        return Neighbourhood((ids,) * N_ACTIONS, (scores,) * N_ACTIONS, True)
    per_ids, per_scores = [], []
    for _ in range(N_ACTIONS):
        n = int(rng.integers(0, min(k, pool.shape[0]) + 1))
        ids = rng.choice(pool, size=n, replace=False).astype(np.int64)
        per_ids.append(ids)
        per_scores.append(rng.uniform(0.5, 6.0, size=n))
    return Neighbourhood(tuple(per_ids), tuple(per_scores), False)


def weighted_estimate(Q, nb, fallback_row):
    """Eq. 1 by hand, plain floats; an action without neighbours keeps ``fallback_row``'s value."""
    q = list(fallback_row)
    for a in range(N_ACTIONS):
        pairs = list(zip(nb.ids[a].tolist(), nb.scores[a].tolist()))
        if pairs:
            q[a] = sum(d * Q[i][a] for i, d in pairs) / sum(d for _, d in pairs)
    return q


def eq2_by_hand(Q, nb, action, target, alpha, held=lambda i: True):
    pairs = [(i, d) for i, d in zip(nb.ids[action].tolist(), nb.scores[action].tolist()) if held(i)]
    if not pairs:
        return
    top = max(d for _, d in pairs)
    for i, d in pairs:
        Q[i][action] += alpha * (d / top) * (target - Q[i][action])


def drive(state, chain, rng, pooled, length, terminal_at_end):
    """Feed ``length`` transitions of a new episode to a rule bound to ``chain`` (``state``) as InstanceAgent would; returns the log."""
    chain.begin_episode([0.0])
    nb = random_neighbourhood(chain, rng, pooled)
    chain.q_buf[chain.slot_of(chain.newest)] = rng.normal(size=N_ACTIONS)
    first = (chain.newest, [float(v) for v in chain.q_buf[chain.slot_of(chain.newest)]])
    log = []
    for step in range(length):
        action, reward = int(rng.integers(N_ACTIONS)), float(rng.normal())
        terminal = terminal_at_end and step == length - 1
        chain.append(action, [0.0], reward, terminal)
        nb_now = random_neighbourhood(chain, rng, pooled)
        held_rows = {i: chain.q_buf[chain.slot_of(i)] for i in range(chain.start, chain.end)}
        q_now = np.asarray(weighted_estimate(held_rows, nb_now, [0.0] * N_ACTIONS))
        chain.q_buf[chain.slot_of(chain.newest)] = q_now
        log.append((nb, action, reward, terminal, chain.newest, q_now.copy()))
        state.update(nb, action, reward, q_now, terminal)
        nb = nb_now
    return first, log


def snapshot(chain):
    return {i: [float(v) for v in chain.q_buf[chain.slot_of(i)]] for i in range(chain.start, chain.end)}


# ------------------------------------------------------------------------ replay


@pytest.mark.parametrize("pooled", [True, False])
@pytest.mark.parametrize("sweeps", [1, 3])
@pytest.mark.parametrize("terminal_at_end", [True, False])
@pytest.mark.parametrize("seed", range(4))
def test_replay_equals_a_brute_force_reimplementation(pooled, sweeps, terminal_at_end, seed):
    alpha, gamma = 0.3, 0.9
    chain, rng = synthetic_episode(seed, pooled)
    rule = WNNMReplayUpdate(alpha=alpha, gamma=gamma, sweeps=sweeps)
    rule.validate()
    Q = snapshot(chain)  # the reference's own copy, updated by hand
    before = {i: row[:] for i, row in Q.items()}
    state = rule.bind(chain)
    (first, row), log = drive(state, chain, rng, pooled, 12, terminal_at_end)
    # online part by hand (q rows of new instances as the agent wrote them)
    Q = before
    Q[first] = row
    for nb, action, reward, terminal, t, q_now in log:
        Q[t] = list(q_now)
        eq2_by_hand(Q, nb, action, reward if terminal else reward + gamma * max(q_now), alpha)
    assert state.episode_length() == 12
    state.end_episode()
    for _ in range(sweeps):
        for k in reversed(range(len(log))):
            nb, action, reward, terminal, t, _ = log[k]
            if terminal:
                target = reward
            else:
                q_t = Q[t] if k == len(log) - 1 else weighted_estimate(Q, log[k + 1][0], Q[t])
                target = reward + gamma * max(q_t)
            eq2_by_hand(Q, nb, action, target, alpha)
    got = snapshot(chain)
    for i in Q:
        np.testing.assert_allclose(got[i], Q[i], rtol=1e-12, atol=1e-12, err_msg=f"instance {i}")
    assert state.episode_length() == 0  # forgotten after the replay


def test_replay_carries_a_late_reward_back_to_the_first_step_in_one_sweep():
    # a corridor of distinct instances, each the only neighbour of the next visit: eq. 2 alone moves
    # only the last one; one backward sweep moves every one (γ^k r at step k from the end, α = 1)
    chain = InstanceChain(1, 1)
    chain.begin_episode([0.0])
    for _ in range(5):
        chain.append(0, [0.0], 0.0)
    chain.q_buf[:] = 0.0
    state = WNNMReplayUpdate(alpha=1.0, gamma=0.5).bind(chain)
    chain.begin_episode([0.0])
    for t in range(5):
        nb = Neighbourhood((np.array([t], dtype=np.int64),), (np.array([1.0]),), True)
        reward = 1.0 if t == 4 else 0.0
        chain.append(0, [0.0], reward, terminal=t == 4)
        state.update(nb, 0, reward, np.zeros(1), t == 4)
    assert chain.q()[:5, 0].tolist() == [0.0, 0.0, 0.0, 0.0, 1.0]
    state.end_episode()
    np.testing.assert_allclose(chain.q()[:5, 0], [0.0625, 0.125, 0.25, 0.5, 1.0])


@pytest.mark.parametrize("pooled", [True, False])
def test_replay_skips_neighbours_evicted_before_the_episode_ended(pooled):
    alpha, gamma, capacity = 0.3, 0.9, 20
    chain, rng = synthetic_episode(5, pooled, history=15, capacity=capacity)
    state = WNNMReplayUpdate(alpha=alpha, gamma=gamma).bind(chain)
    _, log = drive(state, chain, rng, pooled, 12, False)
    assert chain.start > 0  # the oldest instances were evicted during the episode
    Q = snapshot(chain)
    held = lambda i: i >= chain.start  # noqa: E731
    state.end_episode()
    for k in reversed(range(len(log))):
        nb, action, reward, terminal, t, _ = log[k]
        if not held(t):
            continue
        if k == len(log) - 1:
            q_t = Q[t]
        else:
            nxt = log[k + 1][0]
            keep = [a_ids >= chain.start for a_ids in nxt.ids]
            nxt = Neighbourhood(tuple(i[m] for i, m in zip(nxt.ids, keep)), tuple(s[m] for s, m in zip(nxt.scores, keep)),
                                nxt.pooled)
            q_t = weighted_estimate(Q, nxt, Q[t])
        eq2_by_hand(Q, nb, action, reward + gamma * max(q_t), alpha, held)
    got = snapshot(chain)
    for i in Q:
        np.testing.assert_allclose(got[i], Q[i], rtol=1e-12, atol=1e-12)


def test_replay_state_is_cleared_when_a_new_episode_begins_without_end_episode():
    chain, rng = synthetic_episode(1, True)
    state = WNNMReplayUpdate().bind(chain)
    drive(state, chain, rng, True, 5, False)
    assert state.episode_length() == 5
    drive(state, chain, rng, True, 3, False)  # the loop stopped mid-episode, then a new one began
    assert state.episode_length() == 3


def test_an_extra_update_for_the_same_instance_is_not_an_episode_step():
    env = CueCorridor()
    agent = make_agent("wnnm", env.observation_space, env.action_space, seed=0)
    agent = InstanceAgent(env.observation_space, env.action_space, agent.metric, agent.selector, agent.estimator,
                          WNNMReplayUpdate(), agent.policy, seed=0)
    run_episodes(agent, env, 5)
    obs, _ = env.reset(seed=9)
    agent.begin_episode(obs)
    obs, r, term, trunc, _ = env.step(0)
    agent.step(obs, r, term, trunc)
    agent.learn_from_suppressed(1, -1.0)
    assert agent.update_state.episode_length() == 1


# ------------------------------------------------------------------------ lambda


def lambda_by_hand(log, Q, alpha, gamma, lam, cutoff):
    """Naive Q(λ) over neighbourhoods as the docstring states it, with plain floats and a dict of traces."""
    traces: dict[int, list] = {}  # step -> [(i, a, e)], e scaled by α
    for step, (nb, action, reward, terminal, t, q_now) in enumerate(log):
        Q[t] = list(q_now)
        target = reward if terminal else reward + gamma * max(q_now)
        for s in list(traces):
            traces[s] = [(i, b, e * gamma * lam) for i, b, e in traces[s] if e * gamma * lam >= alpha * cutoff]
        pairs = list(zip(nb.ids[action].tolist(), nb.scores[action].tolist()))
        if pairs:
            delta = sum(d * (target - Q[i][action]) for i, d in pairs) / sum(d for _, d in pairs)
        else:  # no neighbours: the error of s_{t-1}'s stored estimate
            delta = target - Q[t - 1][action]
        eq2_by_hand(Q, nb, action, target, alpha)
        for s in traces:
            for i, b, e in traces[s]:
                Q[i][b] += e * delta
        if terminal:
            traces = {}
        elif pairs:
            top = max(d for _, d in pairs)
            traces[step] = [(i, action, alpha * d / top) for i, d in pairs]
    return Q


@pytest.mark.parametrize("pooled", [True, False])
@pytest.mark.parametrize("lam", [0.5, 0.9, 1.0])
@pytest.mark.parametrize("seed", range(3))
def test_lambda_equals_a_brute_force_reimplementation(pooled, lam, seed):
    alpha, gamma, cutoff = 0.3, 0.9, 0.05
    chain, rng = synthetic_episode(seed, pooled)
    Q = snapshot(chain)
    rule = WNNMLambdaUpdate(alpha=alpha, gamma=gamma, lam=lam, trace_cutoff=cutoff)
    rule.validate()
    (first, row), log = drive(rule.bind(chain), chain, rng, pooled, 14, seed == 0)
    Q[first] = row
    expected = lambda_by_hand(log, Q, alpha, gamma, lam, cutoff)
    got = snapshot(chain)
    for i in expected:
        np.testing.assert_allclose(got[i], expected[i], rtol=1e-12, atol=1e-12, err_msg=f"instance {i}")


def agent_run(update, env_id="ibrl/CheeseMaze-v0", episodes=60, seed=3):
    env = gym.make(env_id)
    agent = make_agent("wnnm", env.observation_space, env.action_space, seed=seed)
    if update is not None:
        agent = InstanceAgent(env.observation_space, env.action_space, agent.metric, agent.selector,
                              agent.estimator, update, agent.policy, seed=seed)
    actions = []
    run_episodes(agent, env, episodes, actions=actions)
    return agent, actions


def test_lambda_zero_is_wnnm_bit_for_bit():
    plain, plain_actions = agent_run(None)
    zero, zero_actions = agent_run(WNNMLambdaUpdate(lam=0.0))
    assert plain_actions == zero_actions
    assert plain.chain.q().tobytes() == zero.chain.q().tobytes()
    positive, _ = agent_run(WNNMLambdaUpdate(lam=0.9))
    assert positive.chain.q().tobytes() != plain.chain.q().tobytes()  # the traces do something


def test_traces_stay_bounded_and_are_cleared_at_episode_end():
    gamma, lam, cutoff, k = 0.9, 0.9, 0.01, 8
    rule = WNNMLambdaUpdate(gamma=gamma, lam=lam, trace_cutoff=cutoff)
    env = gym.make("ibrl/Tiger-v0")  # continuing: 100-step episodes
    agent = make_agent("wnnm", env.observation_space, env.action_space, seed=0)
    agent = InstanceAgent(env.observation_space, env.action_space, agent.metric, agent.selector, agent.estimator,
                          rule, agent.policy, seed=0)
    bound = k * (1 + int(np.log(cutoff) / np.log(gamma * lam)) + 1)
    obs, _ = env.reset(seed=0)
    a = agent.begin_episode(obs)
    most, done = 0, False
    while not done:
        obs, r, term, trunc, _ = env.step(a)
        done = term or trunc
        a = agent.step(obs, r, term, trunc)
        if not done:
            most = max(most, agent.update_state.n_traced_pairs())
    assert 2 * k <= most <= bound  # traces span several steps, but no more than the cutoff allows
    assert agent.update_state.n_traced_pairs() == 0  # end_episode cleared them


def test_traces_do_not_cross_an_episode_that_began_without_end_episode():
    chain, rng = synthetic_episode(2, True)
    state = WNNMLambdaUpdate(lam=1.0, gamma=1.0).bind(chain)
    drive(state, chain, rng, True, 6, False)
    assert state.n_traced_pairs() > 0
    drive(state, chain, rng, True, 1, False)
    assert state.n_traced_pairs() <= 4  # only the new episode's one step


@pytest.mark.parametrize("update", [WNNMReplayUpdate(sweeps=2), WNNMLambdaUpdate(lam=0.8, watkins=True)])
def test_same_seed_same_actions_and_values(update):
    import copy

    a1, act1 = agent_run(copy.deepcopy(update), "ibrl/Tiger-v0", episodes=4, seed=5)
    a2, act2 = agent_run(copy.deepcopy(update), "ibrl/Tiger-v0", episodes=4, seed=5)
    assert act1 == act2 and a1.chain.q().tobytes() == a2.chain.q().tobytes()


# --------------------------------------------------------------- the hook itself


class CountingRule(UpdateRuleBase):
    def __init__(self):
        self.ended = []

    def update(self, chain, previous, action, reward, q_now, terminal):
        pass

    def end_episode(self, chain):
        self.ended.append(chain.newest)


def test_the_agent_calls_end_episode_once_per_episode_and_only_when_learning():
    env = CueCorridor()
    base = make_agent("wnnm", env.observation_space, env.action_space, seed=0)
    rule = CountingRule()
    agent = InstanceAgent(env.observation_space, env.action_space, base.metric, base.selector, base.estimator, rule,
                          base.policy, seed=0)
    run_episodes(agent, env, 3)
    assert rule.ended == [2, 5, 8]  # each episode: start, junction, outcome; called at its last instance
    agent.learning = False
    run_episodes(agent, env, 2)
    assert len(rule.ended) == 3


def test_every_built_in_rule_has_the_hook_and_a_rule_without_it_is_refused():
    for cls in (WNNMUpdate, NSMUpdate, QUpdate, WNNMReplayUpdate, WNNMLambdaUpdate):
        assert bind_update(cls(), InstanceChain(1, 2)).end_episode() is None

    class NoHook:
        def update(self, *args):
            pass

    env = CueCorridor()
    base = make_agent("wnnm", env.observation_space, env.action_space, seed=0)
    with pytest.raises(ConfigError, match="end_episode"):
        InstanceAgent(env.observation_space, env.action_space, base.metric, base.selector, base.estimator, NoHook(),
                      base.policy)


@pytest.mark.parametrize("rule, message", [
    (WNNMReplayUpdate(sweeps=0), "sweeps"), (WNNMReplayUpdate(sweeps=1.5), "sweeps"),
    (WNNMLambdaUpdate(lam=1.2), "lam"), (WNNMLambdaUpdate(trace_cutoff=0.0), "trace_cutoff"),
    (WNNMLambdaUpdate(alpha=0.0), "alpha"),
])
def test_bad_parameters_fail_validation(rule, message):
    with pytest.raises(ConfigError, match=message):
        rule.validate()


# --------------------------------------------------------------- the memory is the agent's, not the rule's

from ibrl.agents import MonteCarloUpdate, NStepReturnUpdate  # noqa: E402
from ibrl.agents.updates_chain import EpisodeState  # noqa: E402

EPISODIC = [lambda: WNNMReplayUpdate(sweeps=2), lambda: WNNMLambdaUpdate(lam=0.9), lambda: NStepReturnUpdate(n=3),
            lambda: MonteCarloUpdate()]
SPACE = gym.spaces.MultiDiscrete([3, 2])


def feed(agent, n_steps, seed, episode_every=20):
    """Drive ``agent`` on observations and rewards drawn from ``seed`` (not from its actions); returns actions and Q."""
    rng = np.random.default_rng(seed)
    out = []
    if agent._proposed is None:
        agent.begin_episode(rng.integers(0, SPACE.nvec))
    for j in range(1, n_steps + 1):
        done = j % episode_every == 0
        out.append(agent.step(rng.integers(0, SPACE.nvec), float(rng.integers(0, 2)), done, False))
        if j % 7 == 0 and not done:
            agent.learn_from_suppressed(1, -1.0)
        if done:
            out.append(agent.begin_episode(rng.integers(0, SPACE.nvec)))
    return out, agent.chain.q().tobytes()


def episodic_agent(rule):
    base = make_agent("nsm", SPACE, gym.spaces.Discrete(2), seed=3)
    return InstanceAgent(SPACE, gym.spaces.Discrete(2), base.metric, base.selector, base.estimator, rule, base.policy,
                         seed=3)


@pytest.mark.parametrize("make_rule", EPISODIC)
def test_an_episodic_rule_keeps_its_parameters_only_and_its_memory_is_the_agents(make_rule):
    rule = make_rule()
    agent = episodic_agent(rule)
    feed(agent, 50, seed=1)  # ends mid-episode: the memory holds the running episode
    assert vars(rule) == rule.get_params()
    state = agent.update_state
    assert isinstance(state, EpisodeState) and state.rule is rule and state.chain is agent.chain
    assert agent.clone().update_state.rule is not rule
    with pytest.raises(ConfigError, match=r"rule\.bind\(chain\)"):
        rule.update(agent.chain, agent._previous, 0, 0.0, np.zeros(2), False)


@pytest.mark.parametrize("make_rule", EPISODIC)
def test_a_checkpoint_taken_mid_episode_goes_on_with_the_episode_memory(make_rule, tmp_path):
    agent = episodic_agent(make_rule())
    feed(agent, 50, seed=1)
    agent.save(tmp_path / "agent.ibrl")
    loaded = InstanceAgent.load(tmp_path / "agent.ibrl")
    assert loaded.update_state.rule is loaded.update and loaded.update_state.chain is loaded.chain
    forgetful = InstanceAgent.load(tmp_path / "agent.ibrl")
    forgetful.update_state.clear()  # what a checkpoint without the memory would resume with
    went_on, resumed, forgot = feed(agent, 30, seed=2), feed(loaded, 30, seed=2), feed(forgetful, 30, seed=2)
    assert went_on == resumed
    assert forgot[1] != went_on[1]  # the memory matters to what is learnt next, so the test can tell


class _Bound:
    def __init__(self, chain, with_end=True):
        self.chain, self.calls = chain, 0
        if with_end:
            self.end_episode = lambda: None

    def update(self, previous, action, reward, q_now, terminal):
        self.calls += 1


class BindOnlyRule:
    """A plugin rule written in the bound form only: no update(chain, ...) of its own."""

    def __init__(self, with_end=True):
        self.with_end = with_end

    def bind(self, chain):
        return _Bound(chain, self.with_end)


def test_a_rule_in_the_bound_form_only_is_accepted_and_its_state_is_checked():
    env = CueCorridor()
    base = make_agent("wnnm", env.observation_space, env.action_space, seed=0)
    parts = (base.metric, base.selector, base.estimator)
    agent = InstanceAgent(env.observation_space, env.action_space, *parts, BindOnlyRule(), base.policy, seed=0)
    run_episodes(agent, env, 2)
    assert agent.update_state.calls == 4  # two transitions per episode
    with pytest.raises(ConfigError, match="update's bound state _Bound lacks end_episode of the BoundUpdate protocol"):
        InstanceAgent(env.observation_space, env.action_space, *parts, BindOnlyRule(with_end=False), base.policy)
