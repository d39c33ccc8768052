"""``agent.predict(obs, state, episode_start) -> (action, state)``: rollouts against the frozen memory.

A plain SB3-style loop over ``predict`` gives exactly what ``ibrl.evaluate``
gives under the same resets, episode by episode; neither changes the agent
(its memory, its policy's generator); the rollout's instances are never
match candidates; misuse raises one-line errors.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import ibrl
from ibrl.agents import make_agent
from ibrl.core.errors import InvalidInstanceError, StaleRolloutError

MAZE, TIGER = "ibrl/McCallumMaze-v0", "ibrl/Tiger-v0"


def train(agent, env, steps, seed):
    obs, info = env.reset(seed=seed)
    action = agent.begin_episode(obs, info)
    for _ in range(steps):
        obs, reward, terminated, truncated, info = env.step(action)
        action = agent.step(obs, reward, terminated, truncated, info=info)
        if terminated or truncated:
            obs, info = env.reset()
            action = agent.begin_episode(obs, info)
    return agent


def predict_loop(agent, env, episodes, seed, max_steps, deterministic=True):
    """What an SB3 user writes: one state, ``episode_start`` at each reset, the reward passed on."""
    state, returns = None, []
    for k in range(episodes):
        obs, info = env.reset(seed=seed + k)
        action, state = agent.predict(obs, state, episode_start=np.array([True]), info=info,
                                      deterministic=deterministic)
        total, steps = 0.0, 0
        while True:
            obs, reward, terminated, truncated, info = env.step(action)
            total, steps = total + reward, steps + 1
            if terminated or truncated:
                break
            action, state = agent.predict(obs, state, episode_start=np.array([False]), reward=reward, info=info,
                                          deterministic=deterministic)
            if steps >= max_steps:
                break
        returns.append(total)
    return returns


def fingerprint(agent):
    """What a rollout must not change: the memory's stamp, the values held, the policy's generator."""
    chain = getattr(agent, "chain", None)
    q = None if chain is None else chain.q()
    policy = getattr(agent, "policy", None)
    return agent.memory_stamp(), q, None if policy is None else str(policy.get_state())


def assert_untouched(agent, before):
    stamp, q, rng = fingerprint(agent)
    assert stamp == before[0] and rng == before[2]
    if q is not None:
        np.testing.assert_array_equal(q, before[1])


@pytest.mark.slow
@pytest.mark.parametrize("env_id, steps", [(MAZE, 3000), (TIGER, 2000)])
@pytest.mark.parametrize("name", ["nsm", "wnnm"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_predict_loop_gives_what_evaluate_gives(env_id, steps, name, seed):
    env = gym.make(env_id)
    agent = train(make_agent(name, env.observation_space, env.action_space, seed=seed), env, steps, seed)
    before = fingerprint(agent)
    evaluation = ibrl.evaluate(agent, env, 8, seed=100 + seed, max_steps=60, starts=False)
    assert_untouched(agent, before)
    looped = predict_loop(agent, env, 8, 100 + seed, 60)
    assert_untouched(agent, before)
    assert looped == [ep.ret for ep in evaluation.episodes]
    # and the aliasing diagnostics read the rollout's own neighbourhoods (the .POMDP envs expose true states)
    assert 0.0 < evaluation.figures["neighbour_purity"] <= 1.0


AGENTS = [("nsm", {}), ("wnnm", {}), ("kernel", {}), ("window_kernel", {}), ("nsm_obs", {}), ("tabular_q", {}),
          ("window_q", {"k": 2}), ("random", {}), ("pose_q", {}), ("mfec", {}), ("mfec", {"window": 2}), ("usm", {})]


@pytest.mark.parametrize("name, params", AGENTS)
def test_every_agent_rolls_out_as_evaluate_does_and_stays_untouched(name, params):
    env = gym.make(MAZE)
    agent = train(make_agent(name, env.observation_space, env.action_space, seed=4, **params), env, 600, 4)
    before = fingerprint(agent)
    evaluation = ibrl.evaluate(agent, env, 4, seed=7, max_steps=30, starts=False)
    looped = predict_loop(agent, env, 4, 7, 30)
    assert looped == [ep.ret for ep in evaluation.episodes]
    assert predict_loop(agent, env, 2, 9, 20, deterministic=False) is not None  # the exploring policy rolls out too
    assert_untouched(agent, before)


@pytest.mark.parametrize("name, params", AGENTS)
def test_an_untrained_agent_predicts(name, params):
    env = gym.make(MAZE)
    agent = make_agent(name, env.observation_space, env.action_space, seed=0, **params)
    obs, info = env.reset(seed=0)
    action, state = agent.predict(obs, info=info)
    obs, reward, *_, info = env.step(action)
    assert 0 <= agent.predict(obs, state, reward=reward, info=info)[0] < env.action_space.n


def test_the_rollout_instances_are_never_candidates():
    env = gym.make(MAZE)
    agent = train(make_agent("wnnm", env.observation_space, env.action_space, seed=1), env, 500, 1)
    end = agent.chain.end
    obs, info = env.reset(seed=3)
    action, state = agent.predict(obs, info=info)
    for _ in range(40):
        obs, reward, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            break
        action, state = agent.predict(obs, state, reward=reward, info=info)
        nb = state.memory.neighbourhood
        assert all((ids < end).all() for ids in nb.ids) and agent.chain.end == end
        assert state.memory.query.t >= end  # the rollout's instances sit after the memory, in the twin chain


def test_predict_misuse_raises_one_line_errors():
    env = gym.make(MAZE)
    nsm = train(make_agent("nsm", env.observation_space, env.action_space, seed=0), env, 200, 0)
    obs, info = env.reset(seed=0)
    action, state = nsm.predict(obs)
    assert isinstance(action, int) and "RolloutState" in repr(state)
    obs, reward, *_ = env.step(action)
    with pytest.raises(InvalidInstanceError, match="pass reward="):  # nsm matches rewards: never assumed 0
        nsm.predict(obs, state)
    with pytest.raises(ValueError, match="executed_action"):
        nsm.predict(obs, state, reward=reward, executed_action=99)
    nsm.predict(obs, state, reward=reward, executed_action=0)  # a reflex replaced the proposal: accepted
    other = make_agent("nsm", env.observation_space, env.action_space, seed=0)
    with pytest.raises(StaleRolloutError, match="another agent"):
        other.predict(obs, state)
    train(nsm, env, 1, 5)  # the agent learns: the state no longer applies
    with pytest.raises(StaleRolloutError, match="state=None"):
        nsm.predict(obs, state, reward=reward)
    with pytest.raises(StaleRolloutError):
        nsm.predict(obs, state, episode_start=True)
    with pytest.raises(Exception, match="episode_start"):
        nsm.predict(obs, None, episode_start=np.array([True, False]))
    # wnnm does not match rewards (match_reward=False): reward may be left out
    wnnm = make_agent("wnnm", env.observation_space, env.action_space, seed=0)
    action, state = wnnm.predict(obs)
    wnnm.predict(obs, state)


def test_a_state_re_used_at_episode_start_keeps_its_generator():
    """Exploring rollouts draw from the state's copy of the policy generator, which carries on across episodes."""
    env = gym.make(MAZE)
    agent = train(make_agent("nsm", env.observation_space, env.action_space, seed=2), env, 300, 2)
    agent.policy.epsilon = 0.5
    before = str(agent.policy.get_state())
    obs, info = env.reset(seed=0)
    _, state = agent.predict(obs, None, deterministic=False)
    again = [agent.predict(obs, state, episode_start=True, deterministic=False)[0] for _ in range(30)]
    assert len(set(again)) > 1 and str(agent.policy.get_state()) == before
    fresh = [agent.predict(obs, None, deterministic=False)[0] for _ in range(3)]
    assert len(set(fresh)) == 1  # every fresh state copies the same generator state: the same first draw
