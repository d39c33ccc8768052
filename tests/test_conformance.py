"""check_update_rule, check_policy, check_agent: every built-in conforms, and a broken component fails naming what broke."""

import gymnasium as gym
import numpy as np
import pytest

import ibrl.envs  # noqa: F401  (registers the ibrl/ envs)
from ibrl.agents import make_agent
from ibrl.agents.baselines import RandomAgent
from ibrl.agents.policies import EpsilonGreedy
from ibrl.agents.updates import QUpdate, UpdateRuleBase
from ibrl.core import CheckError, check_agent, check_policy, check_update_rule
from ibrl.core.registry import POLICIES, UPDATES

SMALL = dict(n_steps=80, seeds=(0,))


@pytest.mark.parametrize("name", sorted(UPDATES.builtin_names()))
def test_every_built_in_update_rule_conforms(name):
    assert check_update_rule(UPDATES.get(name)(), **SMALL) is None


@pytest.mark.parametrize("name", sorted(POLICIES.builtin_names()))
def test_every_built_in_policy_conforms(name):
    assert check_policy(POLICIES.get(name)()) is None


@pytest.mark.parametrize("name", ["nsm", "wnnm", "kernel", "window_kernel", "usm", "mfec", "tabular_q", "window_q",
                                  "random"])
def test_built_in_agents_conform(name):
    env = gym.make("ibrl/CheeseMaze-v0")
    assert check_agent(make_agent(name, env.observation_space, env.action_space, seed=0), env, n_steps=60) is None


# ------------------------------------------------------------ broken update rules
class WritesRewards(QUpdate):
    def update(self, chain, previous, action, reward, q_now, terminal):
        super().update(chain, previous, action, reward, q_now, terminal)
        chain.rewards_buf[chain.slot_of(chain.newest)] += 1.0


class WritesNaN(QUpdate):
    def update(self, chain, previous, action, reward, q_now, terminal):
        chain.q_buf[chain.slot_of(chain.newest), action] = np.nan


class NoEpisodeHook:
    def update(self, chain, previous, action, reward, q_now, terminal):
        pass


class ShortSignature(UpdateRuleBase):
    def update(self, chain, previous, action, reward):
        pass


class KeepsEpisodeState(UpdateRuleBase):
    """Starts over on a new chain but not when an episode ends: the step counter runs across episodes."""

    def update(self, chain, previous, action, reward, q_now, terminal):
        if self.__dict__.get("uid") != chain.uid:
            self.uid, self.steps = chain.uid, 0
        self.steps += 1
        before = chain.newest - 1
        if chain.held(before):
            chain.q_buf[chain.slot_of(before), action] += 0.01 * self.steps


class SharedCounter(UpdateRuleBase):
    """State that leaks from one chain to the next."""

    steps = [0]

    def update(self, chain, previous, action, reward, q_now, terminal):
        self.steps[0] += 1
        chain.q_buf[chain.slot_of(chain.newest), 0] = float(self.steps[0])


class CachesOnSelf(QUpdate):
    """Learns as QUpdate does, but keeps the last reward on the rule: running state on the parameters' object."""

    def update(self, chain, previous, action, reward, q_now, terminal):
        self.last_reward = reward
        super().update(chain, previous, action, reward, q_now, terminal)


class _HalfBound:
    def __init__(self, chain):
        self.chain = chain

    def update(self, previous, action, reward, q_now, terminal):
        pass


class BindsWithoutEndEpisode(QUpdate):
    def bind(self, chain):
        return _HalfBound(chain)


@pytest.mark.parametrize("rule, message", [
    (BindsWithoutEndEpisode(), r"^check_update_protocol failed: _HalfBound lacks end_episode of the BoundUpdate "
                               r"protocol$"),
    (CachesOnSelf(), r"^check_update_keeps_parameters_only failed: seed 0: learning changed the rule's own attributes "
                     r"last_reward; keep running state in the state bind\(chain\) returns"),
    (NoEpisodeHook(), r"^check_update_protocol failed: NoEpisodeHook lacks end_episode of the UpdateRule protocol$"),
    (ShortSignature(), r"^check_update_protocol failed: update\(chain, previous, action, reward\) cannot be called as "
                       r"update\(_, _, _, _, _, _\)"),
    (QUpdate(alpha=0.0), r"alpha must be in \(0, 1\]"),  # validate() raises ConfigError itself
    (WritesRewards(), r"^check_update_writes_q_only failed: seed 0, capacity None, global pool, step \d+, "
                      r"update\(.*\): the rule changed chain.rewards_buf; it may write chain.q_buf only$"),
    (WritesNaN(), r"^check_update_writes_q_only failed: .*chain.q_buf holds a value that is not finite$"),
    (SharedCounter(), r"^check_update_determinism failed: seed 0: two clones fed the same stream wrote different Q"),
    (KeepsEpisodeState(), r"^check_update_episode_reset failed: seed 0: after end_episode the rule learnt the next "
                          r"episode differently from a fresh clone"),
])
def test_a_broken_update_rule_fails_naming_the_check_and_the_fault(rule, message):
    with pytest.raises(Exception, match=message):
        check_update_rule(rule, **SMALL)


# ------------------------------------------------------------ broken policies
class AlwaysFirst(EpsilonGreedy):
    def select(self, q, greedy=False, context=None):
        return 0


class Unseeded(EpsilonGreedy):
    def select(self, q, greedy=False, context=None):
        return int(np.random.default_rng().integers(len(q))) if not greedy else super().select(q, greedy, context)


class OffByOne(EpsilonGreedy):
    def select(self, q, greedy=False, context=None):
        return len(q) if not greedy else super().select(q, greedy, context)


class RenamedKeyword(EpsilonGreedy):
    def select(self, q, explore=False, ctx=None):
        return super().select(q, explore, ctx)


@pytest.mark.parametrize("policy, message", [
    (AlwaysFirst(epsilon=0.0), r"^check_policy_greedy failed: seed 0: select\(q=.*, greedy=True\) returned 0, not an "
                               r"int index of a maximum$"),
    (OffByOne(), r"^check_policy_range failed: seed 0: select\(q, greedy=False\) returned 3, not an action of 3$"),
    (Unseeded(), r"^check_policy_seeding failed: seed 0: after seed\(0\) the draws differ"),
    (RenamedKeyword(), r"^check_policy_protocol failed: select\(q, explore=False, ctx=None\) cannot be called as "
                       r"select\(_, greedy=_, context=_\)"),
])
def test_a_broken_policy_fails_naming_the_check_and_the_fault(policy, message):
    with pytest.raises(CheckError, match=message):
        check_policy(policy, seeds=(0,))


# ------------------------------------------------------------ broken agents
class AcceptsNaN(RandomAgent):
    @staticmethod
    def _check_reward(reward):
        return float(reward)


class SharesItself(RandomAgent):
    def frozen_copy(self):
        self.greedy, self.learning = True, False
        return self


class NegativeBytes(RandomAgent):
    def nbytes(self):
        return -1


class BadDiagnostics(RandomAgent):
    def neighbourhood_diagnostics(self):
        return {"purity": 1.0}


class Unregistered(RandomAgent):
    """Conforms, but no registry knows its class: a state file cannot hold it."""


class ProposesOutside(RandomAgent):
    def step(self, *args, **kwargs):
        super().step(*args, **kwargs)
        return self.n_actions


@pytest.mark.parametrize("cls, message", [
    (ProposesOutside, r"^check_agent_actions failed: step 1: the agent proposed 4, not an action of Discrete\(4\)$"),
    (AcceptsNaN, r"^check_agent_errors failed: reward=nan: step\(\) did not raise InvalidInstanceError$"),
    (SharesItself, r"^check_agent_frozen_copy failed: frozen_copy\(\) must return another object"),
    (NegativeBytes, r"^check_agent_capabilities failed: nbytes\(\) returned -1, not an int >= 0$"),
    (BadDiagnostics, r"^check_agent_capabilities failed: neighbourhood_diagnostics\(\) returned \{'purity': 1.0\}"),
    (Unregistered, r"^check_agent_capabilities failed: the agent cannot be saved \(checkpoints would fail\): "),
])
def test_a_broken_agent_fails_naming_the_check_and_the_fault(cls, message):
    env = gym.make("ibrl/CheeseMaze-v0")
    with pytest.raises(CheckError, match=message):
        check_agent(cls(env.observation_space, env.action_space, seed=0), env, n_steps=40)


def test_an_agent_that_forgets_its_seed_fails_the_determinism_check():
    class Unseeded(RandomAgent):
        def begin_episode(self, obs, info=None):
            self._rng = np.random.default_rng()
            return super().begin_episode(obs, info)

    env = gym.make("ibrl/CheeseMaze-v0")
    with pytest.raises(CheckError, match=r"^check_agent_determinism failed: two copies of the agent proposed different "):
        check_agent(Unseeded(env.observation_space, env.action_space, seed=0), env, n_steps=60)


# ------------------------------------------------------------ a metric's top_k shortcut
def test_check_metric_proves_a_top_k_answer_against_the_best_of_the_pool():
    from ibrl.core import MetricCheckError, check_metric
    from ibrl.core.protocols import Neighbourhood
    from ibrl.metrics import NSMMetric
    from ibrl.metrics.top_k_path import HardMatchState

    class OneTooOldState(HardMatchState):
        """A bug: the shortcut's global answer names the instance before each neighbour."""

        def top_k(self, k, pool):
            nb, chain = super().top_k(k, pool), self.chain
            if nb is None or pool != "global" or not nb.members(0)[0].shape[0] or nb.members(0)[0][0] <= chain.start:
                return nb
            ids, scores = nb.members(0)
            return Neighbourhood((ids - 1,) * chain.n_actions, (scores,) * chain.n_actions, True)

    class OneTooOld(NSMMetric):
        state_type = OneTooOldState

    with pytest.raises(MetricCheckError, match=r"^check_top_k_matches_selection failed: seed 0, step \d+: "
                                               r"top_k\(2, 'global'\) returned"):
        check_metric(OneTooOld())
