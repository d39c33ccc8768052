"""nstep and mc: each instance's own value becomes the return that followed it (against direct sums)."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ibrl.agents.updates_return import MonteCarloUpdate, NStepReturnUpdate, return_bound
from ibrl.core import InstanceChain
from ibrl.core.errors import ConfigError
from ibrl.core.protocols import Neighbourhood

EMPTY = Neighbourhood((np.empty(0, dtype=np.int64),), (np.empty(0),), True)


def drive(rule, episodes, n_actions=2, seed=0):
    """Feed ``rule`` (bound to a new chain) the transitions of ``episodes`` (lists of (action, reward, q_now)); return the chain."""
    chain = InstanceChain(1, n_actions, initial_q=-7.0)
    state = rule.bind(chain)
    for ep in episodes:
        chain.begin_episode(np.zeros(1))
        for k, (a, r, q, terminal) in enumerate(ep):
            chain.append(a, np.zeros(1), r)
            state.update(EMPTY, a, r, np.asarray(q, dtype=float), terminal)
        state.end_episode()
    return chain


def expected(ep, n, gamma):
    """Direct sums: G_i = sum_{j < m} gamma^j r_{i+1+j} + gamma^m max q_{i+m} (0 after a terminal step)."""
    out = []
    for i in range(len(ep)):
        m = len(ep) - i if n == 0 else min(n, len(ep) - i)
        g = sum(gamma ** j * ep[i + j][1] for j in range(m))
        last = ep[i + m - 1]
        if not last[3]:
            g += gamma ** m * max(last[2])
        out.append((ep[i][0], g))
    return out


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(0, 5), gamma=st.sampled_from([0.0, 0.5, 0.99, 1.0]))
def test_written_values_are_the_returns(seed, n, gamma):
    rng = np.random.default_rng(seed)
    episodes = []
    for _ in range(3):
        length = int(rng.integers(1, 9))
        ep = [(int(rng.integers(2)), float(rng.normal()), rng.normal(size=2).tolist(), False) for _ in range(length)]
        if rng.random() < 0.5:  # terminated, else cut off (bootstrapped from the last estimate)
            ep[-1] = ep[-1][:3] + (True,)
        episodes.append(ep)
    chain = drive(NStepReturnUpdate(n=n, gamma=gamma, bootstrap="estimate"), episodes)
    t = 0
    for ep in episodes:
        for i, (a, g) in enumerate(expected(ep, n, gamma)):
            row = chain.q_buf[chain.slot_of(t + i)]
            assert row[a] == pytest.approx(g, rel=1e-12, abs=1e-12)
            assert row[1 - a] == -7.0  # the other action's column is never written
        assert chain.q_buf[chain.slot_of(t + len(ep)), :].tolist() == [-7.0, -7.0]  # the last instance
        t += len(ep) + 1


def test_monte_carlo_waits_for_the_end_and_alpha_blends():
    rule = MonteCarloUpdate(gamma=0.5, alpha=0.5)
    chain = InstanceChain(1, 2, initial_q=0.0)
    state = rule.bind(chain)
    chain.begin_episode(np.zeros(1))
    for r in (1.0, 1.0):
        chain.append(0, np.zeros(1), r)
        state.update(EMPTY, 0, r, np.zeros(2), False)
    assert state.pending() == 2 and chain.q_buf[0, 0] == 0.0  # nothing written mid-episode
    chain.append(1, np.zeros(1), 4.0)
    state.update(EMPTY, 1, 4.0, np.zeros(2), True)
    assert state.pending() == 0
    # returns 1 + .5 (1 + .5 * 4) = 2.5, 1 + .5 * 4 = 3, 4; alpha 0.5 from 0
    np.testing.assert_allclose(chain.q_buf[:3, :].max(axis=1), [1.25, 1.5, 2.0])


@pytest.mark.parametrize("n", [0, 1, 3])
def test_a_cut_episode_bootstraps_from_the_estimate_capped_at_what_the_rewards_can_pay(n):
    # Acrobot's case: -1 a step; at the cut, action 0 has no neighbour and reads the optimistic fallback 100
    gamma = 0.5
    cut = [(0, -1.0, [-4.0, -4.0], False), (0, -1.0, [100.0, -5.0], False)]  # the cut, then end_episode
    for rule, bootstrap in ((NStepReturnUpdate(n=n, gamma=gamma), -1.0),  # r_max -1 < 0: one step and the end
                            (NStepReturnUpdate(n=n, gamma=gamma, bootstrap="estimate"), 100.0)):
        chain = drive(rule, [cut])
        last = chain.q_buf[chain.slot_of(1), 0]  # the last transition's return: ids 0, 1, 2
        assert last == -1.0 + gamma * bootstrap
        assert (last < -1.0) == (rule.bootstrap == "observed")  # the old rule wrote 49: above anything paid


def test_the_cap_is_a_function_of_the_chain_and_leaves_estimates_below_it():
    chain = drive(MonteCarloUpdate(gamma=0.5), [[(0, 2.0, [1.0, 3.0], False)]])
    assert return_bound(chain, 0.5) == 4.0  # r_max 2 / (1 - 0.5); the first instance's reward 0 is not a transition
    assert chain.q_buf[chain.slot_of(0), 0] == 2.0 + 0.5 * 3.0  # 3 <= 4: not capped


def test_with_only_negative_rewards_the_cap_is_the_largest_reward_not_the_endless_sum():
    # -1/(1 - gamma) = -2 is the least -1-a-step pays, not the most: a return of one step and the end pays -1
    chain = drive(MonteCarloUpdate(gamma=0.5), [[(0, -1.0, [-1.5, -1.5], False), (0, -3.0, [-1.2, -1.2], False)]])
    assert return_bound(chain, 0.5) == -1.0
    assert return_bound(chain, 0.5) >= max(-1.0, -3.0 + 0.5 * -1.0)  # above every return the chain's episode paid


def test_parameters_are_checked():
    with pytest.raises(ConfigError, match="n must be"):
        NStepReturnUpdate(n=-1).validate()
    with pytest.raises(ConfigError, match="alpha"):
        MonteCarloUpdate(alpha=0).validate()
    with pytest.raises(ConfigError, match="gamma"):
        NStepReturnUpdate(gamma=2).validate()
    with pytest.raises(ConfigError, match="bootstrap must be one of"):
        MonteCarloUpdate(bootstrap="max").validate()
