"""Read-only queries (``HistoryMetric.query``) against the twin-chain reference, for every built-in metric.

A rollout's instance is scored against a frozen chain: by definition, its
scores are what ``reference_scores`` gives for the newest instance of the
twin chain (the frozen chain with the rollout's current episode appended
after it), restricted to the frozen chain's time ids.  On an evicting chain
the twin keeps the frozen chain's start (a candidate's history ends where
the memory does), except for window_rbf, whose candidates keep the windows
they were stored with (its reference there is the unbounded twin).  The
query must also leave the metric as it found it: the frozen metric goes on
scoring the chain exactly as a twin metric that never answered a query.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from ibrl.core import InstanceChain, MetricStateError, compiled
from ibrl.metrics import make_metric
from ibrl.core.chain import twin_chain
from tests.helpers import feed, random_stream

#: (name, params, evicting chains allowed): every built-in metric, with the options that change the match
CONFIGS = [
    ("nsm", {}, True),
    ("nsm", {"match_reward": False, "include_current": False}, True),
    ("nsm", {"match_action": False, "match_reward": False}, True),
    ("nsm", {"match_observation": False}, True),
    ("wnnm", {}, True),  # local features 1, 2 (the chain marks feature 0 global)
    ("wnnm", {"global_features": [0, 1, 2]}, True),  # no local feature
    ("wnnm", {"include_current": False, "match_reward": True}, True),
    ("wnnm", {"base_weight": 0.0, "local_weight": 1.0}, True),
    ("wnnm", {"match_observation": False, "match_action": False}, True),
    ("rbf", {"bandwidth": 0.7}, True),
    ("rbf", {"bandwidth": 0.9, "horizon": 3, "decay": 0.5}, True),
    ("rbf", {"decay": 0.0, "include_current": False, "match_action": False}, True),
    ("hamming", {}, True),
    ("hamming", {"decay": 0.9, "include_current": False}, True),
    ("window_rbf", {"window": 2, "bandwidth": 1.0, "scale": None}, True),
    ("window_rbf", {"window": 3, "bandwidth": 1.5, "scale_warmup": 20, "include_current": False}, False),
]


def make_chain(capacity, levels):
    return InstanceChain(3, 3, capacity=capacity, feature_dtype=np.int64, global_features=(0,), feature_levels=levels)


def episodes_of(rollout):
    """The rollout's current episode after each of its instances (the query side of the twin)."""
    current = []
    for item in rollout:
        current = [item] if item[0] is None else current + [item]
        yield list(current)


def reference(name, params, stream, episode, capacity, levels, frozen):
    """The twin-chain reference for the newest instance of ``episode``, on the frozen chain's time ids."""
    keep_start = capacity is not None and name != "window_rbf"
    twin = make_chain(capacity + len(episode) if keep_start else None, levels)
    for item in stream + episode:
        feed(twin, item)
    assert twin.start == frozen.start or not keep_start
    want = make_metric(name, **params).reference_scores(twin)
    return want[frozen.start - twin.start: frozen.end - twin.start]


def dense(frozen, positions, scores):
    out = np.zeros(len(frozen))
    out[positions] = scores
    return out


@settings(max_examples=40, deadline=None)
@given(config=st.sampled_from(CONFIGS), seed=st.integers(0, 10_000), alphabet=st.integers(1, 3),
       capacity=st.one_of(st.none(), st.integers(8, 40)), with_levels=st.booleans())
def test_queries_equal_the_twin_chain_reference(config, seed, alphabet, capacity, with_levels):
    name, params, evicting = config
    capacity = capacity if evicting else None
    rng = np.random.default_rng(seed)
    stream = random_stream(rng, 60, 3, 3, alphabet, episode_every=12)
    rollout = random_stream(rng, 14, 3, 3, alphabet, episode_every=6)
    levels = (alphabet,) * 3 if with_levels else None
    frozen, metric = make_chain(capacity, levels), make_metric(name, **params)
    for item in stream:
        feed(frozen, item)
        metric.scores(frozen)
    query = metric.start_query(frozen)
    for item, episode in zip(rollout, episodes_of(rollout)):
        action, features, reward = item
        positions, scores = metric.query(frozen, query, -1 if action is None else action, features, reward)
        assert positions.dtype == np.int64 and scores.dtype == np.float64 and (scores > 0).all()
        want = reference(name, params, stream, episode, capacity, levels, frozen)
        np.testing.assert_allclose(dense(frozen, positions, scores), want, rtol=1e-10, atol=1e-12)
    # the queries changed nothing: the metric goes on exactly as one that never answered them
    twin_metric, twin = make_metric(name, **params), make_chain(capacity, levels)
    for item in stream:
        feed(twin, item)
        twin_metric.scores(twin)
    for item in random_stream(rng, 10, 3, 3, alphabet, episode_every=5)[1:]:
        feed(frozen, item)
        feed(twin, item)
        np.testing.assert_array_equal(metric.scores(frozen), twin_metric.scores(twin))


def test_the_fallback_of_a_plugin_metric_is_the_twin_reference():
    """A metric with only ``advance`` and ``reference_score`` is queried through the twin chain."""
    from tests.test_metrics import _Crossing  # a plain HistoryMetric subclass of the metric tests

    rng = np.random.default_rng(3)
    stream = random_stream(rng, 40, 3, 3, 2, episode_every=10)
    frozen = make_chain(None, None)
    metric = _Crossing()
    for item in stream:
        feed(frozen, item)
        metric.scores(frozen)
    query = metric.start_query(frozen)
    rollout = random_stream(rng, 8, 3, 3, 2, episode_every=4)
    for item, episode in zip(rollout, episodes_of(rollout)):
        action, features, reward = item
        positions, scores = metric.query(frozen, query, -1 if action is None else action, features, reward)
        twin = twin_chain(frozen, [(-1 if a is None else a, f, r) for a, f, r in episode])
        np.testing.assert_allclose(dense(frozen, positions, scores), _Crossing().reference_scores(twin)[: len(frozen)])


@pytest.mark.skipif(not compiled.AVAILABLE, reason="IBRL_NO_NUMBA=1: the top-K path declines")
@pytest.mark.parametrize("name, params", [("nsm", {}), ("wnnm", {"global_features": [0, 1, 2]})])
def test_queries_work_after_the_top_k_path_took_over(name, params):
    """The top-K path drops the hash index; a query then builds its own from the chain, and leaves it out of state files."""
    rng = np.random.default_rng(11)
    stream = random_stream(rng, 80, 3, 3, 2, episode_every=15)
    frozen, metric = make_chain(None, None), make_metric(name, **params)
    metric.top_k_after_candidates = 0
    for item in stream:
        feed(frozen, item)
        assert metric.top_k(frozen, 2, "global") is not None
    state = metric.bound_to(frozen)
    assert state.scratch is None  # the dense path's hash index was dropped
    for round_ in range(2):  # the second round extends the cached index by the instances appended since
        query = metric.start_query(frozen)
        rollout = random_stream(rng, 10, 3, 3, 2, episode_every=5)
        for item, episode in zip(rollout, episodes_of(rollout)):
            action, features, reward = item
            positions, scores = metric.query(frozen, query, -1 if action is None else action, features, reward)
            want = reference(name, params, stream, episode, None, None, frozen)
            np.testing.assert_allclose(dense(frozen, positions, scores), want)
        assert state._query_cache is not None and "_query_cache" not in state.__getstate__()
        more = random_stream(rng, 30, 3, 3, 2, episode_every=15)[1:]
        for item in more:
            feed(frozen, item)
            metric.top_k(frozen, 2, "global")
        stream = stream + more


def test_a_query_refuses_a_chain_that_changed_and_must_open_an_episode():
    rng = np.random.default_rng(0)
    frozen, metric = make_chain(None, None), make_metric("nsm")
    for item in random_stream(rng, 20, 3, 3, 2):
        feed(frozen, item)
        metric.scores(frozen)
    query = metric.start_query(frozen)
    with pytest.raises(MetricStateError, match="open an episode"):
        metric.query(frozen, query, 1, np.zeros(3, dtype=np.int64), 0.0)
    frozen.append(0, [0, 0, 0], 0.0)
    with pytest.raises(MetricStateError, match="chain changed"):
        metric.query(frozen, query, -1, np.zeros(3, dtype=np.int64), 0.0)


def test_the_frozen_newest_instance_has_no_next_action():
    """A query's candidates include the chain's newest instance; it votes for no action in a per-action pool."""
    from ibrl.agents.selectors import TopKSelector

    chain = make_chain(None, None)
    chain.begin_episode([0, 0, 0])
    chain.append(1, [1, 1, 1], 0.0)
    nb = TopKSelector(k=2, pool="per_action").select(chain, np.array([0, 1]), np.array([1.0, 2.0]))
    assert [ids.tolist() for ids in nb.ids] == [[], [0], []]  # instance 0 was followed by action 1; 1 by nothing yet
