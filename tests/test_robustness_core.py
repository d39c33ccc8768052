"""Bad input never crashes deep inside numpy, and capacity bounds memory (issue #7, core part)."""

import math
import tracemalloc

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from ibrl.agents import make_agent
from ibrl.core import InstanceChain, InvalidInstanceError, mark_global_features

weird_numbers = st.one_of(
    st.integers(-(2**70), 2**70), st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=3),
    st.none(), st.booleans(), st.lists(st.integers(0, 3), max_size=3),
)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(action=weird_numbers, obs=st.one_of(st.lists(weird_numbers, max_size=4), weird_numbers), reward=weird_numbers,
       levels=st.booleans())
def test_fuzz_append_accepts_valid_input_or_raises_invalid_instance(action, obs, reward, levels):
    chain = InstanceChain(3, 2, feature_dtype=np.int16, feature_levels=(4, 4, 4) if levels else None)
    chain.begin_episode([0, 0, 0])
    before = (len(chain), chain.actions().tolist(), chain.features().tolist(), chain.rewards().tolist())
    try:
        chain.append(action, obs, reward)
    except InvalidInstanceError as exc:
        assert str(exc)  # says what is wrong
        assert (len(chain), chain.actions().tolist(), chain.features().tolist(), chain.rewards().tolist()) == before
        return
    # accepted: it must really be valid
    new = chain.get(chain.newest)
    assert new.action in (0, 1) and math.isfinite(new.reward)
    assert new.features.shape == (3,)
    if levels:
        assert all(0 <= v < 4 for v in new.features.tolist())


@settings(max_examples=100, deadline=None)
@given(obs=st.lists(st.integers(-3, 9), min_size=0, max_size=4), reward=st.one_of(st.floats(), st.integers(-5, 5)))
def test_fuzz_agent_step_with_bad_observations(obs, reward):
    space = mark_global_features(gym.spaces.MultiDiscrete([3, 4, 4]), (0,))
    agent = make_agent("wnnm", space, gym.spaces.Discrete(2), seed=0)
    agent.begin_episode(np.array([0, 0, 0]))
    n = len(agent.chain)
    arr = np.array(obs)
    valid = arr.shape == (3,) and bool(np.all((arr >= 0) & (arr < [3, 4, 4]))) and math.isfinite(float(reward))
    if valid:
        agent.step(arr, reward, False, False)
        assert len(agent.chain) == n + 1
    else:
        with pytest.raises(ValueError):
            agent.step(arr, reward, False, False)
        assert len(agent.chain) == n


@pytest.mark.slow
@pytest.mark.parametrize("name", ["nsm", "wnnm"])
def test_capacity_keeps_chain_index_and_allocations_flat(name):
    space = mark_global_features(gym.spaces.MultiDiscrete([6, 4, 4, 4, 4, 4, 4, 4, 4, 4]), (0, 1))
    agent = make_agent(name, space, gym.spaces.Discrete(3), capacity=1_000, seed=0)
    rng = np.random.default_rng(0)
    obs = rng.integers(0, [6, 4, 2, 2, 2, 2, 2, 2, 2, 2], size=(60_000, 10))
    agent.begin_episode(obs[0])
    tracemalloc.start()
    marks = []
    for t in range(1, 60_000):
        agent.step(obs[t], float(t % 3 == 0), False, False)
        if t in (20_000, 40_000, 59_999):
            marks.append(tracemalloc.get_traced_memory()[0])
    tracemalloc.stop()
    assert len(agent.chain) == 1_000 and agent.chain.physical_size == 1_000
    assert agent.metric_state.index_size() <= 2 * 1_000
    assert marks[2] - marks[0] < 2_000_000, marks  # no growth with the stream once the capacity is reached
