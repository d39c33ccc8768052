"""The top-K path (``metric.top_k``) equals the brute-force reference's top K, and agents act identically with it.

The reference is the selector's top K of ``reference_scores`` (the
recursion walking both histories back), and an independent plain-Python
statement of the rule (descending score, ties towards the most recent; a
global pool with at most k candidates keeps them all in time order).
The index is the compiled (numba) one; with ``IBRL_NO_NUMBA=1`` the path
declines and the properties that need it are skipped.
"""

from __future__ import annotations

from types import SimpleNamespace

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from ibrl.agents import make_agent
from ibrl.agents.selectors import TopKSelector
from ibrl.core import InstanceChain, mark_global_features
from ibrl.core import compiled
from ibrl.metrics import array_suffix_index
from ibrl.metrics import NSMMetric, WNNMMetric
from tests.helpers import feed

pytestmark = pytest.mark.skipif(not compiled.AVAILABLE, reason="IBRL_NO_NUMBA=1: the top-K path declines")

# ----------------------------------------------------------------- streams


@st.composite
def streams(draw):
    """``(n_features, n_actions, items)``; an item is ``(action or None, features, reward)``, None opens an episode.

    Tiny alphabets, several episodes, and copies of earlier stretches (long repeats).
    """
    n_features = draw(st.integers(1, 3))
    n_actions = draw(st.integers(1, 3))
    alphabet = draw(st.integers(1, 3))
    seed = draw(st.integers(0, 2**32 - 1))
    n_steps = draw(st.integers(1, 160))
    episode_rate = draw(st.sampled_from([0.0, 0.02, 0.1, 0.4]))
    repeat_rate = draw(st.sampled_from([0.0, 0.05, 0.2]))
    rng = np.random.default_rng(seed)
    items: list = []
    while len(items) < n_steps:
        if len(items) > 4 and rng.random() < repeat_rate:
            lo = int(rng.integers(0, len(items) - 2))
            hi = int(rng.integers(lo + 1, len(items)))
            # a copy of an earlier stretch, minus its episode starts (they stay where they were)
            items += [item for item in items[lo:hi] if item[0] is not None][: n_steps - len(items)]
            continue
        feats = rng.integers(0, alphabet, n_features)
        if not items or rng.random() < episode_rate:
            items.append((None, feats, 0.0))
        else:
            items.append((int(rng.integers(0, n_actions)), feats, float(rng.integers(0, 2))))
    return n_features, n_actions, items


def _rule_top_k(chain, dense, k, pool):
    """The documented rule in plain Python, on a dense score vector (time ids, scores) per action."""
    ids = [chain.start + j for j, s in enumerate(dense.tolist()) if s > 0]
    scores = {i: float(dense[i - chain.start]) for i in ids}
    if pool == "global":
        if len(ids) > k:
            ids = sorted(ids, key=lambda i: (scores[i], i))[-k:]
        return [(ids, [scores[i] for i in ids])] * chain.n_actions
    out = []
    for a in range(chain.n_actions):
        voters = [i for i in ids if int(chain.actions_buf[chain.slot_of(i + 1)]) == a]
        top = sorted(voters, key=lambda i: (scores[i], i))[-k:]
        out.append((top, [scores[i] for i in top]))
    return out


def _as_lists(neighbourhood):
    return [(ids.tolist(), s.tolist()) for ids, s in zip(neighbourhood.ids, neighbourhood.scores)]


METRICS = {
    "nsm": lambda: NSMMetric(),
    "nsm-no-reward": lambda: NSMMetric(match_reward=False),
    "wnnm-global-only": lambda: WNNMMetric(global_features=[0, 1, 2], base_weight=0.5),
    "wnnm-local-weight-0": lambda: WNNMMetric(global_features=[0], base_weight=2.0, local_weight=0.0),
    "wnnm-reward": lambda: WNNMMetric(global_features=[0, 1, 2], base_weight=1.0, match_reward=True),
    # local features that count: weights vary along a run (the bound m * max weight prunes)
    "wnnm-local": lambda: WNNMMetric(global_features=[0]),
    "wnnm-local-reward": lambda: WNNMMetric(global_features=[0], base_weight=0.75, local_weight=0.25, match_reward=True),
    "wnnm-local-base-0": lambda: WNNMMetric(global_features=[0], base_weight=0.0, local_weight=1.0),  # zero scores drop
    # what cond compares (the episode-start rule holds whatever it is)
    "nsm-observation-only": lambda: NSMMetric(match_action=False, match_reward=False),
    "nsm-no-observation": lambda: NSMMetric(match_observation=False),
    "nsm-no-action": lambda: NSMMetric(match_action=False),
    "wnnm-default-global": lambda: WNNMMetric(match_action=False),  # nothing marked: every feature global
    "wnnm-no-observation": lambda: WNNMMetric(match_observation=False, match_reward=True),  # every feature local
}


def _chain(n_features, n_actions, capacity=None):
    return InstanceChain(n_features, n_actions, capacity=capacity, feature_dtype=np.int64)


def _fit(make, n_features):
    """The metric, with wnnm's global features cut to the chain's width, its top-K path on from the first step."""
    metric = make()
    metric.top_k_after_candidates = 0
    if isinstance(metric, WNNMMetric) and metric.global_features is not None:
        metric.global_features = [g for g in metric.global_features if g < n_features] or [0]
    return metric


# ------------------------------------------------------------- properties


@pytest.mark.parametrize("name", sorted(METRICS))
@pytest.mark.parametrize("pool", ["global", "per_action"])
@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(stream=streams(), k=st.integers(1, 9))
def test_top_k_equals_reference_top_k(name, pool, stream, k):
    n_features, n_actions, items = stream
    chain = _chain(n_features, n_actions)
    fast, dense = _fit(METRICS[name], n_features), _fit(METRICS[name], n_features)
    selector = TopKSelector(k=k, pool=pool)
    for step, item in enumerate(items):
        feed(chain, item)
        got = fast.top_k(chain, k, pool)
        if name == "wnnm-local-base-0" and n_features == 1:  # no local feature: every weight is 0
            assert got is None and dense.sparse_scores(chain)[0].shape[0] == 0
            continue
        assert got is not None
        want = selector.select(chain, *dense.sparse_scores(chain))
        # identical to the two-call path, arrays and order, bit for bit
        assert got.pooled == want.pooled
        assert _as_lists(got) == _as_lists(want), f"step {step}"
        # and to the brute-force reference's top K under the documented rule (weights here sum exactly)
        if step % 7 == 0 or step == len(items) - 1:
            reference = _fit(METRICS[name], n_features).reference_scores(chain)
            assert _as_lists(got) == _rule_top_k(chain, reference, k, pool), f"step {step}"


@pytest.mark.parametrize("name", ["nsm", "nsm-no-reward", "wnnm-global-only", "wnnm-local-weight-0",
                                  "nsm-observation-only", "nsm-no-observation", "wnnm-default-global"])
@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(stream=streams(), k=st.integers(1, 9), capacity=st.integers(2, 40), pool=st.sampled_from(["global", "per_action"]))
def test_top_k_with_eviction_equals_the_dense_path_and_the_unbounded_reference(name, stream, k, capacity, pool):
    """With a capacity: the held instances' top K by their unbounded-twin scores, across rebuilds and long repeats."""
    n_features, n_actions, items = stream
    capped, twin = _chain(n_features, n_actions, capacity=capacity), _chain(n_features, n_actions)
    fast, dense = _fit(METRICS[name], n_features), _fit(METRICS[name], n_features)
    selector = TopKSelector(k=k, pool=pool)
    for step, item in enumerate(items):
        feed(capped, item)
        feed(twin, item)
        got = fast.top_k(capped, k, pool)
        assert got is not None
        want = selector.select(capped, *dense.sparse_scores(capped))
        assert got.pooled == want.pooled
        assert _as_lists(got) == _as_lists(want), f"step {step}"
        if step % 5 == 0 or step == len(items) - 1:
            # the twin's reference, restricted to the held candidates
            reference = _fit(METRICS[name], n_features).reference_scores(twin)[capped.start :]
            # the held window of the twin (the rule reads start, n_actions, slot_of and actions only)
            window = SimpleNamespace(start=capped.start, n_actions=n_actions, slot_of=lambda i: i,
                                     actions_buf=twin.actions_buf)
            assert _as_lists(got) == _rule_top_k(window, reference, k, pool), f"step {step}"


@settings(max_examples=30, deadline=None)
@given(stream=streams(), k=st.integers(1, 9), base=st.floats(0.01, 3.0), local=st.sampled_from([0.0, 0.1, 0.37]),
       pool=st.sampled_from(["global", "per_action"]))
def test_top_k_scores_are_the_dense_paths_float_sums(stream, k, base, local, pool):
    """With weights whose sums round (and, with local features, vary along a run), the shortcut returns the dense path's exact floats."""
    n_features, n_actions, items = stream
    chain = _chain(n_features, n_actions)
    glob = list(range(n_features)) if local == 0.0 else [0]
    fast = WNNMMetric(global_features=glob, base_weight=base, local_weight=local)
    dense = WNNMMetric(global_features=glob, base_weight=base, local_weight=local)
    fast.top_k_after_candidates = 0
    selector = TopKSelector(k=k, pool=pool)
    for item in items:
        feed(chain, item)
        assert _as_lists(fast.top_k(chain, k, pool)) == _as_lists(selector.select(chain, *dense.sparse_scores(chain)))


@settings(max_examples=25, deadline=None)
@given(stream=streams(), k=st.integers(1, 9), every_other=st.booleans())
def test_top_k_called_once_catches_up(stream, k, every_other):
    """A metric that first meets a long chain catches up lazily and answers as one called after every append."""
    n_features, n_actions, items = stream
    chain = _chain(n_features, n_actions)
    every = NSMMetric()
    every.top_k_after_candidates = 0
    for step, item in enumerate(items):
        feed(chain, item)
        if not every_other or step % 2:  # called after some appends only: catches up two at a time
            every.top_k(chain, k, "per_action")
    late = NSMMetric()
    late.top_k_after_candidates = 0
    assert _as_lists(late.top_k(chain, k, "per_action")) == _as_lists(every.top_k(chain, k, "per_action"))
    # another k or pool, or another chain, starts over rather than mixing state
    assert _as_lists(every.top_k(chain, k + 1, "global")) == _as_lists(
        TopKSelector(k=k + 1, pool="global").select(chain, *NSMMetric().sparse_scores(chain)))


def test_top_k_declines_where_it_cannot_be_exact():
    """Capacity, the literal reading and all-zero weights: None, so agents take the dense path."""
    items = [(None, np.array([0, 1]), 0.0)] + [(a % 2, np.array([a % 3 % 2, 1]), 0.0) for a in range(30)]
    capped, plain = _chain(2, 2, capacity=8), _chain(2, 2)
    for item in items:
        feed(capped, item)
        feed(plain, item)

    def eager(metric):
        metric.top_k_after_candidates = 0
        return metric

    assert eager(NSMMetric()).top_k(capped, 3, "per_action") is not None  # exact with eviction too
    assert eager(NSMMetric(include_current=False)).top_k(plain, 3, "per_action") is None
    assert eager(WNNMMetric(global_features=[0])).top_k(plain, 3, "global") is not None  # local feature 1 counts
    assert eager(WNNMMetric(global_features=[0])).top_k(capped, 3, "global") is None
    assert eager(WNNMMetric(global_features=[0], base_weight=0.0, local_weight=0.0)).top_k(plain, 3, "global") is None
    assert eager(WNNMMetric(global_features=[0], local_weight=0.0)).top_k(plain, 3, "global") is not None
    assert eager(NSMMetric()).top_k(plain, 300, "per_action") is None  # 2 * 301 cache slots per state
    # by default it waits for an aliased stream: here 30 instances, a few candidates a step
    assert NSMMetric().top_k(plain, 3, "per_action") is None

    class Reversed(TopKSelector):
        def select(self, chain, positions, scores):
            return super().select(chain, positions[::-1].copy(), scores[::-1].copy())

    assert Reversed(k=3).top_k_request() is None
    assert TopKSelector(k=3, pool="per_action").top_k_request() == (3, "per_action")


# ------------------------------------------------------------------ agents


class Ring(gym.Env):
    """The issue's ring: 50 states, actions +1, -1, stay; observation ``state % 7``; reward 1 at state 0.

    ``local=True`` adds a local feature ``state % 3`` (wnnm's weights then vary along a match).
    """

    def __init__(self, episode_length=700, local=False):
        space = gym.spaces.MultiDiscrete([7, 3]) if local else gym.spaces.Discrete(7)
        self.observation_space = mark_global_features(space, (0,))
        self.action_space = gym.spaces.Discrete(3)
        self.episode_length = episode_length
        self.local = local

    def _obs(self):
        return np.array([self.state % 7, self.state % 3]) if self.local else self.state % 7

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.state, self.t = int(self.np_random.integers(50)), 0
        return self._obs(), {}

    def step(self, action):
        self.state = (self.state + (1, -1, 0)[int(action)]) % 50
        self.t += 1
        return self._obs(), float(self.state == 0), False, self.t >= self.episode_length, {}


def _run(agent, n_steps, seed, local=False):
    env = Ring(local=local)
    obs, _ = env.reset(seed=seed)
    action = agent.begin_episode(obs)
    actions, values = [action], [agent.action_values()]
    for _ in range(n_steps):
        obs, reward, terminated, truncated, _ = env.step(action)
        action = agent.step(obs, reward, terminated, truncated)
        actions.append(action)
        values.append(agent.action_values())
        if terminated or truncated:
            obs, _ = env.reset()
            action = agent.begin_episode(obs)
            actions.append(action)
            values.append(agent.action_values())
    return actions, np.array(values), agent.chain.q()


@pytest.mark.parametrize("name, overrides, after, local", [
    ("nsm", {}, 0, False),
    ("nsm", {}, 40, False),  # the dense path first, the top-K path once about 40 candidates a step are met
    ("nsm", {"metric": {"match_reward": False}, "selector": {"k": 3}}, 0, False),
    ("wnnm", {}, 0, False),
    ("wnnm", {"metric": {"base_weight": 0.3}, "selector": {"pool": "per_action"}}, 0, False),
    ("wnnm", {}, 0, True),  # the default preset with a local feature that counts
    ("wnnm", {"metric": {"base_weight": 0.3, "local_weight": 0.7}}, 40, True),
    ("nsm", {"capacity": 500}, 0, False),  # rebuilt every 500 steps, carries across the window's start
    ("wnnm", {"capacity": 300, "metric": {"local_weight": 0.0}}, 0, True),
    ("wnnm", {"capacity": 500}, 0, True),  # declines (local weights read evicted features): dense on both sides
])
def test_agent_is_bit_identical_with_and_without_the_shortcut(name, overrides, after, local):
    space, actions = Ring(local=local).observation_space, gym.spaces.Discrete(3)
    fast = make_agent(name, space, actions, seed=5, **{k: dict(v) if isinstance(v, dict) else v for k, v in overrides.items()})
    slow = make_agent(name, space, actions, seed=5, **{k: dict(v) if isinstance(v, dict) else v for k, v in overrides.items()})
    fast.metric.top_k_after_candidates = after
    slow.use_top_k = False
    got, want = _run(fast, 3000, seed=11, local=local), _run(slow, 3000, seed=11, local=local)
    assert got[0] == want[0]
    assert np.array_equal(got[1], want[1])
    assert np.array_equal(got[2], want[2])
    # the shortcut really ran (or, with a capacity and local weights, really declined)
    state = fast.metric_state.top
    declines = overrides.get("capacity") is not None and local and overrides.get("metric", {}).get("local_weight") != 0.0
    assert (state is not None) == (not declines)
    assert slow.metric_state.top is None


def test_a_pickled_agent_keeps_its_index_and_acts_the_same():
    """The index is plain data (numpy arrays and ints): a pickled agent goes on bit for bit."""
    import pickle

    space, actions = Ring(local=True).observation_space, gym.spaces.Discrete(3)
    agent = make_agent("wnnm", space, actions, seed=3)
    agent.metric.top_k_after_candidates = 0
    env = Ring(local=True)
    obs, _ = env.reset(seed=2)
    action = agent.begin_episode(obs)
    for _ in range(400):
        obs, reward, terminated, truncated, _ = env.step(action)
        action = agent.step(obs, reward, terminated, truncated)
    index = agent.metric_state.top["index"]
    plain = (int, float, bool, dict, np.ndarray)
    assert all(isinstance(v, plain) for v in vars(index).values()), vars(index)
    restored = pickle.loads(pickle.dumps(agent))
    for _ in range(300):
        obs, reward, terminated, truncated, _ = env.step(action)
        action = agent.step(obs, reward, terminated, truncated)
        assert restored.step(obs, reward, terminated, truncated) == action
        assert np.array_equal(restored.action_values(), agent.action_values())


def test_a_warmup_compiles_in_the_background_and_the_reference_answers_meanwhile():
    import threading

    gate = threading.Event()
    warmup = compiled.Warmup("test kernels", gate.wait)
    assert not warmup.usable() and not warmup.usable()  # the first call started the thread; the caller goes on
    assert warmup._thread.is_alive()
    gate.set()
    assert warmup.wait() and warmup.usable()


def test_the_path_says_in_one_line_when_it_takes_over(caplog):
    chain = _chain(1, 2)
    feed(chain, (None, np.array([0]), 0.0))
    for a in [0, 1, 0, 0, 1, 0, 0, 1] * 20:
        feed(chain, (a, np.array([a]), 0.0))
    array_suffix_index.KERNELS.wait()
    metric = NSMMetric()
    metric.top_k_after_candidates = 1
    with caplog.at_level("INFO", logger="ibrl"):
        got = metric.top_k(chain, 2, "per_action")
        again = metric.top_k(chain, 2, "per_action")
    want = TopKSelector(k=2, pool="per_action").select(chain, *NSMMetric().sparse_scores(chain))
    assert _as_lists(got) == _as_lists(again) == _as_lists(want)
    lines = [r.getMessage() for r in caplog.records if "takes over" in r.getMessage()]
    assert lines == [f"NSMMetric: the compiled top-K path takes over at time id {chain.newest} (k=2, pool per_action)"]


def test_ibrl_no_numba_runs_the_reference_path():
    """``IBRL_NO_NUMBA=1``: the top-K path declines, so the dense path (its reference) answers; no kernel compiles."""
    import os
    import subprocess
    import sys

    code = """
import numpy as np
from ibrl.core import InstanceChain, compiled
from ibrl.metrics import NSMMetric
from ibrl.metrics.array_suffix_index import KERNELS
assert not compiled.AVAILABLE and compiled.numba is None
chain = InstanceChain(1, 2, feature_dtype=np.int64)
chain.begin_episode(np.array([0]))
for a in [0, 1, 0, 0, 1, 0, 0, 1]:
    chain.append(a, np.array([a]), 0.0)
metric = NSMMetric()
metric.top_k_after_candidates = 0
assert metric.top_k(chain, 2, "per_action") is None and not KERNELS.wait()
"""
    env = {**os.environ, "IBRL_NO_NUMBA": "1"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
