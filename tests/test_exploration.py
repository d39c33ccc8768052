"""Directed exploration: the novelty bonus from the neighbourhood's familiarity."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import ibrl.envs  # noqa: F401  (registers the .POMDP problems)
from ibrl.agents import EpsilonGreedy, InstanceAgent, NoveltyBonus, Softmax, TopKSelector, action_familiarity, make_agent
from ibrl.core import ConfigError, InstanceChain, Neighbourhood, PolicyContext
from ibrl.metrics import WNNMMetric
from tests.test_app_cli import QUIET, ibrl
from tests.helpers import run_episodes


def small_chain():
    """Instances 0..5 in one episode with the actions 1, 2, 1, 0, 2 leading into 1..5, then a new episode."""
    chain = InstanceChain(1, 3)
    chain.begin_episode([0.0])
    for a in (1, 2, 1, 0, 2):
        chain.append(a, [0.0], 0.0)
    chain.begin_episode([0.0])  # instance 6: instance 5 closed its episode, no next action
    chain.append(0, [0.0], 0.0)
    return chain


def test_pooled_familiarity_sums_the_scores_of_the_neighbours_by_their_next_action():
    chain = small_chain()
    ids, scores = np.array([0, 1, 2, 5], dtype=np.int64), np.array([2.0, 3.0, 4.0, 7.0])
    context = PolicyContext(chain, Neighbourhood((ids,) * 3, (scores,) * 3, True))
    # next actions: 0 -> 1, 1 -> 2, 2 -> 1, 5 -> none (episode boundary)
    np.testing.assert_array_equal(action_familiarity(context), [0.0, 6.0, 3.0])
    np.testing.assert_array_equal(action_familiarity(context, counted=True), [0.0, 2.0, 1.0])
    policy = NoveltyBonus(beta=0.6)
    np.testing.assert_allclose(policy.bonus(context), [0.6, 0.6 / np.sqrt(7.0), 0.6 / 2.0])
    counted = NoveltyBonus(beta=0.6, familiarity="count")
    np.testing.assert_allclose(counted.bonus(context), [0.6, 0.6 / np.sqrt(3.0), 0.6 / np.sqrt(2.0)])


def test_per_action_familiarity_is_each_pool_of_its_own():
    chain = small_chain()
    nb = Neighbourhood((np.array([3], dtype=np.int64), np.array([0, 2], dtype=np.int64), np.empty(0, np.int64)),
                       (np.array([1.5]), np.array([2.0, 6.0]), np.empty(0)), False)
    context = PolicyContext(chain, nb)
    np.testing.assert_array_equal(action_familiarity(context), [1.5, 8.0, 0.0])
    np.testing.assert_allclose(NoveltyBonus(beta=1.0).bonus(context), [1 / np.sqrt(2.5), 1 / 3.0, 1.0])


def test_the_bonus_of_an_action_decays_as_its_history_repeats():
    # the robot "dances": the same global reading, turning (action 1) again and again
    chain = InstanceChain(2, 3, feature_dtype=np.int64, global_features=(0,), feature_levels=(2, 2))
    metric, selector, policy = WNNMMetric(), TopKSelector(k=8, pool="global"), NoveltyBonus(beta=1.0)
    chain.begin_episode([0, 0])
    bonuses = []
    for _ in range(12):
        chain.append(1, [0, 0], 0.0)
        positions, scores = metric.sparse_scores(chain)
        bonuses.append(policy.bonus(PolicyContext(chain, selector.select(chain, positions, scores))))
    bonuses = np.array(bonuses)
    turn = bonuses[:, 1]
    assert turn[0] == 1.0  # no neighbour has turned yet
    assert np.all(np.diff(turn[1:]) < 0) and turn[-1] < 0.2  # ever more (and longer) matches turned next
    assert np.all(bonuses[:, [0, 2]] == 1.0)  # untried here: the full bonus


def test_greedy_selection_ignores_the_bonus_and_exploration_uses_it():
    chain = small_chain()
    ids, scores = np.array([0, 2], dtype=np.int64), np.array([5.0, 5.0])  # both followed by action 1
    context = PolicyContext(chain, Neighbourhood((ids,) * 3, (scores,) * 3, True))
    q = np.array([0.0, 0.5, 0.45])
    policy = NoveltyBonus(beta=1.0, epsilon=0.0)
    policy.seed(0)
    assert policy.select(q, greedy=True, context=context) == 1
    assert policy.select(q, greedy=True) == 1  # no context needed when greedy
    assert policy.select(q, greedy=False, context=context) == 2  # 0.45 + 1 beats 0.5 + 1/sqrt(11) and 0 + 1
    with pytest.raises(ConfigError, match="context"):
        policy.select(q, greedy=False)


def test_plain_policies_accept_and_ignore_the_context():
    context = PolicyContext(small_chain(), Neighbourhood((np.empty(0, np.int64),) * 3, (np.empty(0),) * 3, True))
    q = np.array([0.0, 1.0, 0.5])
    for policy in (EpsilonGreedy(0.0), Softmax(0.01)):
        policy.seed(0)
        assert policy.select(q, False, context) == policy.select(q, False) == 1


def novelty_run(policy, seed=4, episodes=40, env_id="ibrl/CheeseMaze-v0"):
    env = gym.make(env_id)
    base = make_agent("wnnm", env.observation_space, env.action_space, seed=seed)
    agent = InstanceAgent(env.observation_space, env.action_space, base.metric, base.selector, base.estimator,
                          base.update, policy, seed=seed)
    actions = []
    run_episodes(agent, env, episodes, actions=actions)
    return actions, agent.chain.q()


def test_novelty_is_bit_identical_under_a_seed_and_changes_the_behaviour():
    policy = NoveltyBonus(beta=0.5)
    a1, q1 = novelty_run(copy.deepcopy(policy))
    a2, q2 = novelty_run(copy.deepcopy(policy))
    assert a1 == a2 and q1.tobytes() == q2.tobytes()
    a3, _ = novelty_run(EpsilonGreedy(0.1))
    assert a1 != a3


def test_the_bonus_spreads_exploration_over_the_actions():
    # cheese maze, no ε at all: greedy on Q alone sticks to a few actions early; the bonus tries all of them
    plain, _ = novelty_run(NoveltyBonus(beta=0.0, epsilon=0.0), episodes=10)
    bonus, _ = novelty_run(NoveltyBonus(beta=1.0, epsilon=0.0), episodes=10)
    counts = lambda actions: np.bincount(actions, minlength=4) / len(actions)  # noqa: E731
    assert counts(bonus).min() > counts(plain).min()


@pytest.mark.parametrize("policy, message", [
    (NoveltyBonus(beta=-1.0), "beta"), (NoveltyBonus(beta=float("inf")), "beta"),
    (NoveltyBonus(epsilon=1.5), "epsilon"), (NoveltyBonus(familiarity="sum"), "familiarity"),
])
def test_bad_parameters_fail_validation(policy, message):
    with pytest.raises(ConfigError, match=message):
        policy.validate()


@pytest.mark.slow
@pytest.mark.parametrize("overrides", [
    ["update=wnnm_replay", "update.sweeps=2", "policy=novelty", "policy.beta=0.3"],
    ["update=wnnm_lambda", "update.lam=0.7", "policy=novelty", "policy.familiarity=count"],
])
def test_the_new_boxes_compose_and_run_from_the_command_line(tmp_path, overrides):
    ibrl(*overrides, "train.steps=200", "train.eval_interval=100", "eval.max_steps=20", "output.plots=false",
         "output.checkpoint=false", *QUIET, "hydra.run.dir=run", cwd=tmp_path)
    config = (tmp_path / "run" / "config.yaml").read_text()
    assert "NoveltyBonus" in config and ("WNNMReplayUpdate" in config or "WNNMLambdaUpdate" in config)
    metrics = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert metrics["train_steps"] == 200 and 0 <= metrics["starts_reached"] <= 3
