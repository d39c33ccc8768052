"""Fast paths of every metric against their brute-force references."""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from ibrl.core import ConfigError, InstanceChain, Metric, MetricStateError, check_metric
from ibrl.core.check import CHECKS, MetricCheckError, metric_checks, parametrize_with_checks
from ibrl.metrics import METRICS, HammingMetric, HistoryMetric, NSMMetric, RBFMetric, WNNMMetric, make_metric
from tests.helpers import feed, random_stream

ALL = [
    NSMMetric(),
    NSMMetric(match_reward=False, include_current=False),
    WNNMMetric(),
    WNNMMetric(include_current=False, match_reward=True),
    WNNMMetric(base_weight=0.0, local_weight=1.0),
    NSMMetric(match_action=False, match_reward=False),
    WNNMMetric(match_observation=False, match_action=False),
    RBFMetric(bandwidth=0.7),
    RBFMetric(decay=0.0, include_current=False, match_action=False),
    HammingMetric(),
    HammingMetric(decay=0.9, include_current=False),
]


@parametrize_with_checks(ALL, n_steps=160, seeds=(0, 1))
def test_builtin_metrics_pass_every_check(metric, check):
    check(metric)


def test_metric_checks_are_named_and_complete():
    names = [name for name, _ in metric_checks(NSMMetric())]
    assert names == [check.__name__ for check in CHECKS] and len(set(names)) == len(names)
    assert {"check_fast_path_equals_reference", "check_episode_boundaries", "check_eviction",
            "check_sparse_equals_dense", "check_scores_dtype_shape", "check_determinism"} <= set(names)


def test_builtin_metrics_satisfy_the_protocol():
    for metric in ALL:
        assert isinstance(metric, Metric) and isinstance(metric, HistoryMetric)
        assert metric.validate() is None and isinstance(metric.include_current, bool)


def chains(stream, n_features, capacity=None, levels=None):
    return InstanceChain(n_features, 3, capacity=capacity, feature_dtype=np.int64, global_features=(0,), feature_levels=levels)


@settings(max_examples=25, deadline=None)
@given(
    seed=st.integers(0, 10_000),
    name=st.sampled_from(["nsm", "wnnm", "rbf", "hamming"]),
    include_current=st.booleans(),
    alphabet=st.integers(1, 3),
    capacity=st.one_of(st.none(), st.integers(2, 30)),
    with_levels=st.booleans(),
)
def test_fast_path_equals_reference_on_random_chains(seed, name, include_current, alphabet, capacity, with_levels):
    rng = np.random.default_rng(seed)
    stream = random_stream(rng, 90, 3, 3, alphabet, episode_every=15)
    levels = (alphabet,) * 3 if with_levels else None
    chain = chains(stream, 3, capacity, levels)
    twin = chains(stream, 3, None, levels)
    fast = make_metric(name, include_current=include_current)
    ref = make_metric(name, include_current=include_current)
    for item in stream:
        feed(chain, item)
        feed(twin, item)
        got = fast.scores(chain)
        want = ref.reference_scores(twin)[chain.start :] if len(twin) > 1 else np.zeros(0)
        np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-12)


def test_nsm_score_is_the_match_length():
    chain = InstanceChain(1, 2, feature_dtype=np.int64)
    chain.begin_episode([0])
    for a, o in [(0, 1), (1, 2), (0, 1), (1, 2), (0, 1)]:
        chain.append(a, [o], 0.0)
    # history ... (0,1)(1,2)(0,1): instance 3 (=(1,2)) vs t=5 (0,1): no; instance 1 (0,1) vs t: 1 + d(0, 4) = 1 (0 is an episode start, 4 is (1,2))
    s = NSMMetric().scores(chain)
    assert s.tolist() == [0.0, 1.0, 0.0, 3.0, 0.0]  # instance 3 matches (0,1)(1,2)(0,1) back to instance 1
    s_lit = NSMMetric(include_current=False).scores(chain)
    # literal reading: d'(i, t) = d(i-1, t-1), i.e. how well the histories *before* i and t match
    assert s_lit.tolist() == [0.0, 0.0, 0.0, 2.0, 0.0]  # d(2, 4) = 2: (1,2)(0,1) before both


def test_wnnm_weights_global_twice_local():
    chain = InstanceChain(3, 2, feature_dtype=np.int64, global_features=(0,))
    chain.begin_episode([0, 0, 0])
    chain.append(1, [5, 1, 2], 0.0)
    chain.append(1, [5, 1, 9], 0.0)  # same action and global feature; one of two local features equal
    s = WNNMMetric().scores(chain)
    assert s.tolist() == [0.0, 1.5]  # w = 1 + 0.5 * 1; instance 0 has another action
    s2 = WNNMMetric(base_weight=2.0, local_weight=1.0).scores(chain)
    assert s2.tolist() == [0.0, 3.0]


def test_matches_never_cross_an_episode_boundary():
    chain = InstanceChain(1, 2, feature_dtype=np.int64)
    for _ in range(2):
        chain.begin_episode([0])
        chain.append(0, [1], 0.0)
    # instance 3 (second episode) vs instance 1: match (0,1) then instance 2 vs 0 are both episode starts
    s = NSMMetric().scores(chain)
    assert s.tolist() == [0.0, 2.0, 0.0]
    chain.begin_episode([1])
    assert NSMMetric(match_reward=False).scores(chain).tolist() == [0.0, 0.0, 0.0, 0.0]  # actions differ (-1 vs 0)


def test_sparse_scores_are_the_nonzero_part():
    rng = np.random.default_rng(3)
    chain = InstanceChain(2, 2, feature_dtype=np.int64, global_features=(0,))
    metric = WNNMMetric()
    for item in random_stream(rng, 200, 2, 2, 2):
        feed(chain, item)
        pos, vals = metric.sparse_scores(chain)
        dense = metric.scores(chain)
        np.testing.assert_array_equal(pos, np.flatnonzero(dense))
        np.testing.assert_array_equal(vals, dense[pos])
        assert pos.dtype == np.int64 and vals.dtype == np.float64
        assert np.all(np.diff(pos) > 0)


def test_a_bound_state_cannot_fall_behind_an_evicting_chain():
    """The chain pushes every append into its bound states: read after many evictions, the scores are the unbounded twin's."""
    chain = InstanceChain(1, 2, capacity=5, feature_dtype=np.int64)
    twin = InstanceChain(1, 2, feature_dtype=np.int64)
    state, reference = NSMMetric().bind(chain), NSMMetric()
    for c in (chain, twin):
        c.begin_episode([0])
        for t in range(13):
            c.append(0, [t % 2], 0.0)
    assert chain.start == 9
    np.testing.assert_array_equal(state.scores(), reference.reference_scores(twin)[chain.start:])
    assert state.scores().max() > len(chain)  # matches reaching back past the window, carried from evicted instances


def test_wnnm_without_marked_global_features_takes_every_feature_as_global():
    """No marking, no option: every feature global, i.e. an exact match of the observation weighted base_weight."""
    rng = np.random.default_rng(5)
    unmarked = InstanceChain(2, 2, feature_dtype=np.int64)
    marked = InstanceChain(2, 2, feature_dtype=np.int64, global_features=(0, 1))
    default, explicit = WNNMMetric(), WNNMMetric(global_features=[0, 1])
    nsm = NSMMetric(match_reward=False)
    for item in random_stream(rng, 120, 2, 2, 2, episode_every=20):
        feed(unmarked, item)
        feed(marked, item)
        got = default.scores(unmarked)
        np.testing.assert_array_equal(got, explicit.scores(marked))
        np.testing.assert_array_equal(got, nsm.scores(unmarked))  # base_weight 1: the match length
    assert default.uniform_weight(unmarked) == 1.0  # the top-K path's uniform case
    chain = InstanceChain(2, 2, feature_dtype=np.int64)
    chain.begin_episode([0, 0])
    chain.append(0, [0, 1], 0.0)
    chain.append(0, [0, 1], 0.0)
    assert WNNMMetric(global_features=[1]).scores(chain).tolist() == [0.0, 1.5]  # the explicit option still holds
    assert WNNMMetric(global_features=[]).scores(chain).tolist() == [0.0, 2.0]
    with pytest.raises(ConfigError, match=r"global_features \[3\] outside the chain's 2 features"):
        WNNMMetric(global_features=[3]).check_chain(chain)


MATCHES = [dict(match_action=a, match_observation=o, match_reward=r)
           for a in (True, False) for o in (True, False) for r in (True, False) if a or o or r]


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 10_000),
    name=st.sampled_from(["nsm", "wnnm", "wnnm-local"]),
    match=st.sampled_from(MATCHES),
    include_current=st.booleans(),
    alphabet=st.integers(1, 3),
    capacity=st.one_of(st.none(), st.integers(2, 30)),
)
def test_match_switches_fast_path_equals_reference(seed, name, match, include_current, alphabet, capacity):
    rng = np.random.default_rng(seed)
    stream = random_stream(rng, 90, 3, 3, alphabet, episode_every=12)
    params = dict(match, include_current=include_current)
    if name == "wnnm-local":
        params["global_features"] = [0] if match["match_observation"] else None
    make = lambda: make_metric("nsm" if name == "nsm" else "wnnm", **params)  # noqa: E731
    chain, twin = chains(stream, 3, capacity, (alphabet,) * 3), chains(stream, 3, None, (alphabet,) * 3)
    fast, ref = make(), make()
    for item in stream:
        feed(chain, item)
        feed(twin, item)
        want = ref.reference_scores(twin)[chain.start :] if len(twin) > 1 else np.zeros(0)
        np.testing.assert_array_equal(fast.scores(chain), want)


def test_what_each_match_switch_compares():
    chain = InstanceChain(1, 3, feature_dtype=np.int64)
    chain.begin_episode([0])
    chain.append(0, [1], 1.0)   # 1
    chain.append(1, [2], 0.0)   # 2
    chain.append(2, [1], 0.0)   # 3: vs 1: other action, same observation, other reward
    scores = {tuple(sorted(k for k, v in m.items() if v)): NSMMetric(**m).scores(chain).tolist() for m in MATCHES}
    assert scores[("match_observation",)] == [0.0, 1.0, 0.0]     # observation 1 at instance 1
    assert scores[("match_action", "match_observation")] == [0.0, 0.0, 0.0]
    assert scores[("match_reward",)] == [0.0, 0.0, 1.0]          # rewards 0, 0 at 2, 3; 1 vs 2 differ (1.0 vs 0.0)
    assert scores[("match_action",)] == [0.0, 0.0, 0.0]
    # an episode start only matches an episode start, whatever is compared
    chain.begin_episode([0])
    assert NSMMetric(match_action=False, match_reward=False).scores(chain).tolist() == [1.0, 0.0, 0.0, 0.0]
    with pytest.raises(ConfigError, match="all False"):
        NSMMetric(match_action=False, match_observation=False, match_reward=False)
    with pytest.raises(ConfigError, match="match_observation=False"):
        WNNMMetric(global_features=[0], match_observation=False)


@pytest.mark.parametrize("cls, params, message", [
    (RBFMetric, {"bandwidth": 0.0}, "rbf: bandwidth must be a positive number, got 0.0"),
    (RBFMetric, {"bandwidth": float("inf")}, "bandwidth"),
    (RBFMetric, {"decay": 1.0}, r"decay must be a number in \[0, 1\), got 1.0"),
    (HammingMetric, {"decay": -0.1}, "decay"),
    (HammingMetric, {"match_action": "yes"}, "match_action must be True or False"),
    (WNNMMetric, {"base_weight": -1.0}, "wnnm: base_weight must be a finite number >= 0"),
    (WNNMMetric, {"local_weight": float("nan")}, "local_weight"),
    (WNNMMetric, {"global_features": [0, -1]}, "global_features must be None or a list of feature indices"),
    (WNNMMetric, {"global_features": 3}, "global_features"),
    (NSMMetric, {"match_reward": None}, "match_reward must be True or False"),
    (NSMMetric, {"match_action": 0}, "match_action must be True or False"),
    (WNNMMetric, {"match_observation": "no"}, "match_observation must be True or False"),
    (NSMMetric, {"include_current": 1}, "include_current must be True or False, got 1"),
])
def test_bad_parameters_raise_at_construction(cls, params, message):
    with pytest.raises(ConfigError, match=message):
        cls(**params)


def test_registry_names_and_unknown_name():
    assert {"nsm", "wnnm", "rbf", "hamming"} <= set(METRICS.names())
    with pytest.raises(KeyError, match="unknown metric 'nsn'; available: .*hamming.*nsm"):
        make_metric("nsn")


def test_params_are_introspectable_and_clonable():
    m = WNNMMetric(local_weight=0.25)
    assert m.get_params()["local_weight"] == 0.25
    c = m.clone()
    assert c is not m and c.get_params() == m.get_params()
    assert "local_weight=0.25" in repr(m)


class _Broken(NSMMetric):
    """Adds 1 to every score of its fast path: must fail the checker."""

    def advance(self, chain, t, prev_ids, prev_scores, scratch):
        ids, vals = super().advance(chain, t, prev_ids, prev_scores, scratch)
        return ids, vals + 1.0


def test_check_metric_catches_a_wrong_metric_and_names_the_check():
    with pytest.raises(MetricCheckError, match=r"^check_\w+ failed: .*(differs from reference|sparse_scores)"):
        check_metric(_Broken())


class _Forgetful(NSMMetric):
    """Drops the carry on the fast path: the reference check must name it."""

    def advance(self, chain, t, prev_ids, prev_scores, scratch):
        ids, vals = super().advance(chain, t, prev_ids, prev_scores, scratch)
        return ids, np.ones(ids.shape[0])


class _Unsorted(NSMMetric):
    """Returns its ids in descending order."""

    def advance(self, chain, t, prev_ids, prev_scores, scratch):
        ids, vals = super().advance(chain, t, prev_ids, prev_scores, scratch)
        return ids[::-1].copy(), vals[::-1].copy()


class _Crossing(HistoryMetric):
    """Matches on features alone and carries across episode starts, fast path and reference alike."""

    def advance(self, chain, t, prev_ids, prev_scores):
        ids = np.arange(chain.start, t, dtype=np.int64)
        same = (chain.features_buf[chain.slot_of(ids)] == chain.features_buf[chain.slot_of(t)]).all(axis=1)
        ids = ids[same]
        carry = dict(zip(prev_ids.tolist(), prev_scores.tolist()))
        return ids, np.array([1.0 + carry.get(i - 1, 0.0) for i in ids.tolist()])

    def reference_score(self, chain, i, t):
        total = 0.0
        while i >= chain.start and np.array_equal(chain.get(i).features, chain.get(t).features):
            total, i, t = total + 1.0, i - 1, t - 1
        return total


@pytest.mark.parametrize("metric, failing", [
    (_Forgetful(), "check_fast_path_equals_reference"),
    (_Unsorted(), "check_advance_output"),
    (_Crossing(), "check_episode_boundaries"),
])
def test_each_check_catches_its_bug(metric, failing):
    results = {}
    for name, check in metric_checks(metric, n_steps=120, seeds=(0,)):
        try:
            check(metric)
            results[name] = None
        except MetricCheckError as err:
            results[name] = str(err)
    assert results[failing] is not None, results


def test_a_metric_must_implement_the_abstract_methods():
    class Half(HistoryMetric):
        def advance(self, chain, t, prev_ids, prev_scores):
            return prev_ids, prev_scores

    with pytest.raises(TypeError, match="reference_score"):
        Half()


def test_a_metric_needs_no_private_attribute():
    """The public contract alone: advance returns (ids, scores), reference_score walks back."""

    class SameAction(HistoryMetric):
        """d(i, t) = 1 + d(i-1, t-1) while the actions agree (observations ignored)."""

        def __init__(self, include_current: bool = True):
            self.include_current = include_current

        def advance(self, chain, t, prev_ids, prev_scores):
            ids = np.arange(chain.start, t, dtype=np.int64)
            a = chain.actions_buf[chain.slot_of(ids)]
            keep = a == chain.actions_buf[chain.slot_of(t)]
            ids = ids[keep]
            vals = np.ones(ids.shape[0])
            if not chain.is_episode_start(t):
                carry = dict(zip(prev_ids.tolist(), prev_scores.tolist()))
                vals += [carry.get(i - 1, 0.0) for i in ids.tolist()]
            return ids, vals

        def reference_score(self, chain, i, t):
            total = 0.0
            while i >= chain.start and chain.get(i).action == chain.get(t).action:
                total += 1.0
                if chain.is_episode_start(i) or chain.is_episode_start(t):
                    break
                i, t = i - 1, t - 1
            return total

    for include_current in (True, False):
        check_metric(SameAction(include_current=include_current), n_steps=120, seeds=(0, 1))
    assert SameAction().get_params() == {"include_current": True}


def test_hard_match_memory_stays_bounded_with_capacity():
    rng = np.random.default_rng(0)
    chain = InstanceChain(3, 2, capacity=100, feature_dtype=np.int64)
    metric = NSMMetric(match_reward=False)
    for item in random_stream(rng, 3000, 3, 2, 3, episode_every=10**9):
        feed(chain, item)
        metric.sparse_scores(chain)
    assert metric.bound_to(chain).index_size() <= 2 * 100


def test_validation_runs_once_after_the_outermost_init_and_keeps_the_signature():
    import inspect

    calls = []

    class Scaled(NSMMetric):
        def __init__(self, scale: float = 1.0, match_reward: bool = True):
            super().__init__(match_reward=match_reward)
            self.scale = scale  # set after the parent's __init__: validate must not run before this

        def validate(self):
            calls.append(self.scale)
            super().validate()

    Scaled(scale=2.0)
    assert calls == [2.0]
    assert list(inspect.signature(Scaled).parameters) == ["scale", "match_reward"]
    assert list(inspect.signature(WNNMMetric).parameters)[:2] == ["global_features", "base_weight"]
    assert Scaled(scale=3.0).get_params() == {"scale": 3.0, "match_reward": True}


def test_one_off_reads_leave_no_state_on_the_chain_and_a_kept_metric_reads_incrementally():
    import copy

    import gymnasium as gym

    from ibrl.agents import make_agent

    rng = np.random.default_rng(3)
    stream = random_stream(rng, 120, 3, 2, 3, episode_every=30)
    chain = InstanceChain(3, 2, capacity=50, feature_dtype=np.int64)
    for item in stream[:60]:
        feed(chain, item)
    for _ in range(20):  # throw-away metrics: each read replays, none stays registered to be pushed
        assert NSMMetric().scores(chain).shape == (len(chain) - 1,)
    assert chain.bound_states == []
    kept, twin = NSMMetric(match_reward=False), InstanceChain(3, 2, feature_dtype=np.int64)  # the unbounded twin
    reference = NSMMetric(match_reward=False)
    for item in stream[:60]:
        feed(twin, item)
    kept.scores(chain)
    state = chain.bound_states[0]
    assert len(chain.bound_states) == 1 and state.metric is not kept and vars(kept) == kept.get_params()
    for item in stream[60:]:  # read after every append: the same state, pushed, and exact under eviction
        feed(chain, item)
        feed(twin, item)
        np.testing.assert_array_equal(kept.scores(chain), reference.scores(twin)[chain.start:])
        assert chain.bound_states == [state]
    assert copy.deepcopy(chain).bound_states == []  # a cache: not copied (nor saved) with the chain
    del kept
    assert chain.bound_states == []  # released with its metric
    space = gym.spaces.MultiDiscrete([3, 2])
    agent = make_agent("nsm", space, gym.spaces.Discrete(2), seed=0)
    agent.begin_episode(space.sample())
    for _ in range(10):
        agent.step(space.sample(), 1.0, False, False)
    np.testing.assert_array_equal(agent.metric.scores(agent.chain), agent.metric_state.scores())
    assert agent.chain.bound_states == [agent.metric_state]  # the agent's own state answered
