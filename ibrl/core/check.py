"""Conformance checks for metrics (cf. gymnasium's ``check_env``, scikit-learn's ``check_estimator``).

Each property of the :class:`~ibrl.core.Metric` contract is one named check,
a function ``check_<property>(metric, settings)`` that raises
:class:`MetricCheckError` or returns None:

======================================  ==================================================
``check_params_and_clone``              ``get_params``/``clone`` round-trip; ``validate()``
                                        and a bool ``include_current`` are declared
``check_advance_output``                (metrics with ``advance``) each step returns
                                        int64 ascending ids in ``start .. t-1`` and
                                        float64 finite scores >= 0 of the same shape
``check_scores_dtype_shape``            ``scores`` is float64, shape ``(len - 1,)``,
                                        finite and >= 0, also on 0- and 1-instance chains
``check_sparse_equals_dense``           ``sparse_scores`` is exactly the non-zero part of
                                        ``scores``, positions strictly ascending
``check_fast_path_equals_reference``    the incremental scores equal ``reference_scores``
                                        on random chains with several episodes
``check_called_once_equals_incremental`` a fresh metric called once at the end agrees with
                                        one called after every append
``check_literal_reading``               (metrics with an ``include_current`` parameter)
                                        ``include_current=False`` gives ``d(i-1, t-1)``
``check_episode_boundaries``            no match crosses an episode start
``check_eviction``                      with a capacity, held instances keep the scores of
                                        the unbounded twin
``check_determinism``                   clones fed the same stream agree bit for bit, and a
                                        metric handed a second chain starts over
``check_top_k_matches_selection``       (:class:`~ibrl.core.protocols.TopKCapable` metrics)
                                        every ``top_k`` answer holds the ``k`` best of its
                                        pool by (score, recency)
``check_query_equals_twin_reference``   a rollout's read-only query scores as the
                                        reference on the twin chain (frozen chain +
                                        the rollout's episode)
======================================  ==================================================

:func:`metric_checks` yields ``(name, check)`` pairs, :func:`check_metric`
runs them all, and :func:`parametrize_with_checks` gives each its own pytest
id.  The chains are random, with small alphabets (so matches are long); even
seeds declare the chain's ``feature_levels`` (enabling packed fast paths),
odd seeds do not.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Callable, Iterator

import numpy as np

from ibrl.core.chain import InstanceChain, twin_chain
from ibrl.core.protocols import Bindable, TopKCapable, bind_metric


class CheckError(AssertionError):
    """A component broke a property its conformance check checks; the message names the check and what broke."""


class MetricCheckError(CheckError):
    """A metric broke one of the properties :func:`check_metric` checks; the message names the check."""


@dataclass(frozen=True)
class CheckSettings:
    """The random chains the checks run on (see :func:`check_metric` for each field)."""

    n_steps: int = 250
    seeds: tuple = (0, 1, 2)
    n_features: int = 3
    n_actions: int = 2
    alphabet: int = 2
    capacity: int = 40
    global_features: tuple | None = (0,)
    rtol: float = 1e-9
    reference_every: int = 4

    def chain(self, seed: int, capacity: int | None = None) -> InstanceChain:
        levels = (self.alphabet,) * self.n_features if seed % 2 == 0 else None
        return InstanceChain(self.n_features, self.n_actions, capacity=capacity, feature_dtype=np.int64,
                             global_features=self.global_features, feature_levels=levels)

    def stream(self, rng, n_steps: int, episode_every: float = 30) -> list:
        """``(action or None, features, reward)`` items; ``None`` opens an episode."""
        items = []
        for step in range(n_steps):
            feats = rng.integers(0, self.alphabet, self.n_features)
            if step == 0 or rng.random() < 1.0 / episode_every:
                items.append((None, feats, 0.0))
            else:
                items.append((int(rng.integers(0, self.n_actions)), feats, float(rng.integers(0, 2))))
        return items

    def close(self, a, b) -> bool:
        return np.allclose(a, b, rtol=self.rtol, atol=1e-12)


def _fresh(metric):
    return metric.clone() if hasattr(metric, "clone") else type(metric)(**metric.get_params())


def _feed(chain, item):
    action, feats, reward = item
    if action is None:
        chain.begin_episode(feats)
    else:
        chain.append(action, feats, reward)


def _streams(settings: CheckSettings):
    """``(seed, stream)`` for each seed: the main random chain of every check."""
    for seed in settings.seeds:
        yield seed, settings.stream(np.random.default_rng(seed), settings.n_steps)


def _check_vector(where, chain, scores):
    if not isinstance(scores, np.ndarray) or scores.dtype != np.float64:
        raise MetricCheckError(f"{where}: scores must be a float64 ndarray, got {type(scores).__name__} {getattr(scores, 'dtype', '')}")
    if scores.shape != (max(len(chain) - 1, 0),):
        raise MetricCheckError(f"{where}: scores has shape {scores.shape}, expected ({max(len(chain) - 1, 0)},)")
    if not np.isfinite(scores).all() or (scores < 0).any():
        raise MetricCheckError(f"{where}: scores must be finite and >= 0, got {scores}")


# ---------------------------------------------------------------------- checks
def check_params_and_clone(metric, settings: CheckSettings) -> None:
    """``clone()`` / ``type(m)(**get_params())`` rebuild an equal metric; ``validate`` and ``include_current`` exist."""
    if not callable(getattr(metric, "validate", None)):
        raise MetricCheckError("the metric has no validate() method (the Metric protocol declares it)")
    if metric.validate() is not None:
        raise MetricCheckError("validate() must return None")
    if not isinstance(getattr(metric, "include_current", None), (bool, np.bool_)):
        raise MetricCheckError(f"include_current must be a bool, got {getattr(metric, 'include_current', None)!r}")
    params = metric.get_params()
    for copy in (_fresh(metric), type(metric)(**params)):
        if type(copy) is not type(metric) or copy.get_params() != params:
            raise MetricCheckError(f"a clone has other parameters: {copy.get_params()} vs {params}")
        if copy is metric:
            raise MetricCheckError("clone() returned the metric itself, not a fresh one")


def check_advance_output(metric, settings: CheckSettings) -> None:
    """Every ``advance`` step returns int64 ascending ids in ``start .. t-1`` and float64 finite scores >= 0."""
    if not callable(getattr(metric, "advance", None)) or not isinstance(metric, Bindable):
        return
    for seed, stream in _streams(settings):
        for capacity in (None, settings.capacity):
            chain = settings.chain(seed, capacity)
            state = _fresh(metric).bind(chain)
            inner = state._advance

            def advance(chain, t, prev_ids, prev_scores, *scratch, inner=inner, seed=seed, capacity=capacity):
                ids, vals = inner(chain, t, prev_ids, prev_scores, *scratch)
                where = f"seed {seed}, capacity {capacity}, advance(t={t})"
                for name, arr, dtype in (("ids", ids, np.int64), ("scores", vals, np.float64)):
                    if not isinstance(arr, np.ndarray) or arr.dtype != dtype or arr.ndim != 1:
                        raise MetricCheckError(f"{where}: {name} must be a 1-d {np.dtype(dtype)} ndarray, got "
                                               f"{type(arr).__name__} {getattr(arr, 'dtype', '')} {getattr(arr, 'shape', '')}")
                if ids.shape != vals.shape:
                    raise MetricCheckError(f"{where}: ids has shape {ids.shape} but scores {vals.shape}")
                if ids.shape[0] and (ids[0] < chain.start or ids[-1] >= t or (np.diff(ids) <= 0).any()):
                    raise MetricCheckError(f"{where}: ids must be strictly ascending within {chain.start}..{t - 1}, got {ids[:8]}")
                if not np.isfinite(vals).all() or (vals < 0).any():
                    raise MetricCheckError(f"{where}: scores must be finite and >= 0, got {vals[:8]}")
                return ids, vals

            state._advance = advance  # the bound state's step, checked (this state only)
            for item in stream:
                _feed(chain, item)
            state.unbind()


def check_scores_dtype_shape(metric, settings: CheckSettings) -> None:
    """``scores`` is a float64 vector of length ``len(chain) - 1``, finite and >= 0, from the first instance on."""
    empty = settings.chain(0)
    _check_vector("empty chain", empty, _fresh(metric).scores(empty))
    for seed, stream in _streams(settings):
        chain = settings.chain(seed)
        m = bind_metric(_fresh(metric), chain)
        for step, item in enumerate(stream):
            _feed(chain, item)
            _check_vector(f"seed {seed}, step {step}", chain, m.scores())


def check_sparse_equals_dense(metric, settings: CheckSettings) -> None:
    """``sparse_scores`` is the non-zero part of ``scores``: int64 positions strictly ascending, float64 values > 0."""
    for seed, stream in _streams(settings):
        chain = settings.chain(seed)
        m = bind_metric(_fresh(metric), chain)
        for step, item in enumerate(stream):
            _feed(chain, item)
            where = f"seed {seed}, step {step}"
            pos, vals = m.sparse_scores()
            if not (isinstance(pos, np.ndarray) and pos.dtype == np.int64 and isinstance(vals, np.ndarray) and vals.dtype == np.float64):
                raise MetricCheckError(f"{where}: sparse_scores must return (int64, float64) arrays, got "
                                       f"({getattr(pos, 'dtype', type(pos))}, {getattr(vals, 'dtype', type(vals))})")
            dense = m.scores()
            nz = np.flatnonzero(dense)
            if not (np.array_equal(pos, nz) and settings.close(vals, dense[nz])):
                raise MetricCheckError(f"{where}: sparse_scores is not the non-zero part of scores (positions {pos[:5]} vs {nz[:5]})")


def check_fast_path_equals_reference(metric, settings: CheckSettings) -> None:
    """Bound to a chain, the state's ``scores`` equal ``reference_scores`` (every ``reference_every``-th step and the last)."""
    for seed, stream in _streams(settings):
        chain = settings.chain(seed)
        m = bind_metric(_fresh(metric), chain)
        for step, item in enumerate(stream):
            _feed(chain, item)
            got = m.scores()
            if step % settings.reference_every and step != len(stream) - 1:
                continue
            ref = _fresh(metric).reference_scores(chain)
            if not settings.close(got, ref):
                bad = np.flatnonzero(~np.isclose(got, ref, rtol=settings.rtol, atol=1e-12))
                raise MetricCheckError(f"seed {seed}, step {step}: fast path differs from reference at positions "
                                       f"{bad[:5].tolist()}: {got[bad[:5]]} vs {ref[bad[:5]]}")


def check_called_once_equals_incremental(metric, settings: CheckSettings) -> None:
    """A metric bound to a whole chain at the end (replaying it) equals one bound before the first append."""
    for seed, stream in _streams(settings):
        chain = settings.chain(seed)
        m = bind_metric(_fresh(metric), chain)
        for item in stream:
            _feed(chain, item)
            m.sparse_scores()
        if not settings.close(bind_metric(_fresh(metric), chain).scores(), m.scores()):
            raise MetricCheckError(f"seed {seed}: a metric bound at the end disagrees with the one bound from the start")


def check_literal_reading(metric, settings: CheckSettings) -> None:
    """With ``include_current=False``, entry ``i`` at ``t`` is ``d(i-1, t-1)`` (0 if ``i`` or ``t`` opens an episode)."""
    params = metric.get_params()
    if "include_current" not in params:
        return
    for seed, stream in _streams(settings):
        chain = settings.chain(seed)
        current = bind_metric(type(metric)(**{**params, "include_current": True}), chain)
        literal = bind_metric(type(metric)(**{**params, "include_current": False}), chain)
        before = np.zeros(0)
        for step, item in enumerate(stream):
            _feed(chain, item)
            now, lit = current.scores(), literal.scores()
            want = np.zeros_like(lit)
            if not chain.is_episode_start(chain.newest) and len(chain) > 2:
                want[1:] = before[: len(want) - 1]
                want[[j for j in range(len(want)) if chain.is_episode_start(chain.start + j)]] = 0.0
            if not settings.close(lit, want):
                raise MetricCheckError(f"seed {seed}, step {step}: include_current=False is not d(i-1, t-1)")
            before = now


def check_episode_boundaries(metric, settings: CheckSettings) -> None:
    """Scores inside an episode do not depend on what happened before it began."""
    for seed in settings.seeds:
        rng = np.random.default_rng(seed + 10_007)
        tail = settings.stream(rng, 20, episode_every=10**9)
        pasts = (settings.stream(rng, 20, episode_every=10**9), settings.stream(rng, 20, episode_every=10**9))
        a, b = settings.chain(seed), settings.chain(seed)
        for item_a, item_b in zip(*pasts):
            _feed(a, item_a)
            _feed(b, item_b)
        ma, mb = bind_metric(_fresh(metric), a), bind_metric(_fresh(metric), b)
        for step, item in enumerate(tail):
            _feed(a, item)
            _feed(b, item)
            if not settings.close(ma.scores()[20:], mb.scores()[20:]):
                raise MetricCheckError(f"seed {seed}, step {step} of an episode: scores inside the episode depend on "
                                       "the previous episode (a match crossed the boundary)")


def check_eviction(metric, settings: CheckSettings) -> None:
    """With a ``capacity``, the held instances keep the scores they have in the unbounded chain."""
    for seed, stream in _streams(settings):
        capped, twin = settings.chain(seed, settings.capacity), settings.chain(seed)
        mc, mt = bind_metric(_fresh(metric), capped), bind_metric(_fresh(metric), twin)
        for step, item in enumerate(stream):
            _feed(capped, item)
            _feed(twin, item)
            sc = mc.scores()
            _check_vector(f"seed {seed}, step {step} (capacity {settings.capacity})", capped, sc)
            if not settings.close(sc, mt.scores()[capped.start :]):
                raise MetricCheckError(f"seed {seed}, step {step}: with capacity {settings.capacity}, "
                                       "held scores differ from the unbounded chain's")


def check_determinism(metric, settings: CheckSettings) -> None:
    """Two clones fed the same stream agree bit for bit; a metric bound to another chain before gives the same on a new one."""
    for seed, stream in _streams(settings):
        used = _fresh(metric)
        warm = settings.chain(seed + 1)
        warm_state = bind_metric(used, warm)
        for item in settings.stream(np.random.default_rng(seed + 20_011), 50):
            _feed(warm, item)
            warm_state.sparse_scores()
        chain = settings.chain(seed)
        m, again = bind_metric(_fresh(metric), chain), bind_metric(used, chain)
        for step, item in enumerate(stream):
            _feed(chain, item)
            a, b = m.scores(), again.scores()
            if not np.array_equal(a, b):
                raise MetricCheckError(f"seed {seed}, step {step}: a metric that scored another chain first gives "
                                       "other scores than a fresh clone (state leaked between chains, or randomness)")


def _reference_top_k(chain, positions, scores, k: int, pool: str) -> list[set]:
    """Per action, the ``(id, score)`` pairs of the ``k`` best by (score, recency): what a top-K selector keeps."""
    ids = positions + chain.start
    if pool == "global":
        groups = [np.ones(ids.shape[0], bool)]
    else:
        following = chain.next_actions(ids)
        groups = [following == a for a in range(chain.n_actions)]
    out = []
    for sel in groups:
        best = sorted(zip(scores[sel].tolist(), ids[sel].tolist()))[-k:]
        out.append({(i, s) for s, i in best})
    return out * (chain.n_actions if pool == "global" else 1)


def check_top_k_matches_selection(metric, settings: CheckSettings) -> None:
    """(metrics with ``top_k``) each answer holds the ``k`` best of the pool by (score, recency), with their scores.

    A metric with a ``top_k_after_candidates`` threshold is checked with it
    at 0, so that its shortcut answers from the first step; declining
    (``None``) is always allowed.
    """
    if not isinstance(bind_metric(_fresh(metric), settings.chain(0)), TopKCapable):
        return
    for seed, stream in _streams(settings):
        for k, pool in ((2, "global"), (3, "per_action")):
            chain, shortcut = settings.chain(seed), _fresh(metric)
            if hasattr(shortcut, "top_k_after_candidates"):
                shortcut.top_k_after_candidates = 0
            shortcut, dense = bind_metric(shortcut, chain), bind_metric(_fresh(metric), chain)
            for step, item in enumerate(stream):
                _feed(chain, item)
                answer = shortcut.top_k(k, pool)
                want = _reference_top_k(chain, *dense.sparse_scores(), k, pool)
                if answer is None:
                    continue
                got = [{(int(i), float(s)) for i, s in zip(*answer.members(a))} for a in range(chain.n_actions)]
                if len(got) != len(want) or any(g != w and not _close_pairs(g, w, settings) for g, w in zip(got, want)):
                    raise MetricCheckError(f"seed {seed}, step {step}: top_k({k}, {pool!r}) returned {got}, "
                                           f"but the {k} best by (score, recency) are {want}")


def _close_pairs(got: set, want: set, settings: CheckSettings) -> bool:
    """The same ids, with scores equal within the checks' tolerance."""
    g, w = sorted(got), sorted(want)
    return [i for i, _ in g] == [i for i, _ in w] and settings.close([s for _, s in g], [s for _, s in w])


def check_query_equals_twin_reference(metric, settings: CheckSettings) -> None:
    """A rollout's query against a frozen chain scores as the reference on the twin chain (frozen chain + the rollout's episode).

    What ``agent.predict`` and evaluation use (``metric.query``; skipped for
    a metric without it).  The chain is the stream's first two thirds, the
    rollout its last third; the chain and the metric's scores on it do not
    change.  (A metric that learns its units from the stream must have
    settled them by then.)
    """
    if not isinstance(metric, Bindable):
        return
    for seed, stream in _streams(settings):
        cut = 2 * len(stream) // 3
        chain = settings.chain(seed)
        m = _fresh(metric).bind(chain)
        if not callable(getattr(m, "query", None)):
            return
        for item in stream[:cut]:
            _feed(chain, item)
            m.sparse_scores()
        before = m.scores()
        query, episode = m.start_query(), []
        for step, (action, feats, reward) in enumerate(stream[cut:]):
            action = -1 if action is None or step == 0 else action
            episode = [(action, feats, reward)] if action == -1 else episode + [(action, feats, reward)]
            pos, vals = m.query(query, action, np.asarray(feats, dtype=chain.feature_dtype), reward)
            got = np.zeros(len(chain))
            got[pos] = vals
            want = _fresh(metric).reference_scores(twin_chain(chain, episode))[: len(chain)]
            if not settings.close(got, want):
                bad = np.flatnonzero(~np.isclose(got, want, rtol=settings.rtol, atol=1e-12))
                raise MetricCheckError(f"seed {seed}, rollout step {step}: the query differs from the twin chain's "
                                       f"reference at positions {bad[:5].tolist()}: {got[bad[:5]]} vs {want[bad[:5]]}")
        if len(chain) != cut or not np.array_equal(m.scores(), before):
            raise MetricCheckError(f"seed {seed}: answering queries changed the chain or the metric's scores")


#: The checks in the order :func:`metric_checks` yields them (cheap ones first).
CHECKS: tuple[Callable[[object, CheckSettings], None], ...] = (
    check_params_and_clone,
    check_advance_output,
    check_scores_dtype_shape,
    check_sparse_equals_dense,
    check_fast_path_equals_reference,
    check_called_once_equals_incremental,
    check_literal_reading,
    check_episode_boundaries,
    check_eviction,
    check_determinism,
    check_top_k_matches_selection,
    check_query_equals_twin_reference,
)


def metric_checks(metric=None, **settings) -> Iterator[tuple[str, Callable[[object], None]]]:
    """Yield ``(name, check)`` for every check; ``check(metric)`` raises MetricCheckError or returns None.

    ``settings`` are the keyword arguments of :func:`check_metric` (other
    than ``metric``) and apply to every check.  ``metric`` is accepted for
    symmetry with scikit-learn and ignored: every check takes the metric it
    runs on as its argument and works on fresh clones of it.
    """
    conf = CheckSettings(**settings)
    for check in CHECKS:
        yield check.__name__, functools.partial(check, settings=conf)


def check_metric(metric, n_steps: int = 250, seeds=(0, 1, 2), n_features: int = 3, n_actions: int = 2,
                 alphabet: int = 2, capacity: int = 40, global_features=(0,), rtol: float = 1e-9,
                 reference_every: int = 4) -> None:
    """Run every check of :func:`metric_checks` on ``metric``; raise MetricCheckError naming the first that fails.

    ``metric`` is used only as a template: every check runs on fresh clones
    (``metric.clone()`` or ``type(metric)(**metric.get_params())``).

    Parameters
    ----------
    metric:
        The metric to check: a :class:`~ibrl.core.Metric` with ``clone()``
        or ``get_params()`` (e.g. a subclass of
        :class:`ibrl.metrics.HistoryMetric`).  Not modified.
    n_steps:
        Instances in each random chain (episode starts included).
    seeds:
        One random chain per seed (``numpy.random.default_rng(seed)``); even
        seeds declare the chain's ``feature_levels`` (enabling packed fast
        paths), odd seeds do not.
    n_features:
        Features per instance (integer codes, stored as int64).
    n_actions:
        Number of actions.
    alphabet:
        Codes per feature (``0 .. alphabet - 1``) and actions are drawn
        uniformly; rewards are 0 or 1.  Small values make long matches.
    capacity:
        Capacity of the evicting chains (>= 2).
    global_features:
        Feature indices the chains declare global (WNNM's split), or
        ``None``.
    rtol:
        Relative tolerance of every comparison (absolute tolerance 1e-12).
    reference_every:
        Compare with ``reference_scores`` every this many steps (>= 1); the
        reference is O(N·L) per call, so 1 is slow on long chains.

    Returns
    -------
    None

    Raises
    ------
    MetricCheckError
        ``"<check name> failed: <what, seed, step>"``.
    Exception
        Whatever the metric itself raises (e.g. ``ConfigError`` for
        parameters that do not fit the chains, :class:`~ibrl.core.MetricStateError`)
        propagates unchanged.
    """
    settings = dict(n_steps=n_steps, seeds=tuple(seeds), n_features=n_features, n_actions=n_actions,
                    alphabet=alphabet, capacity=capacity, rtol=rtol, reference_every=reference_every,
                    global_features=None if global_features is None else tuple(global_features))
    for name, check in metric_checks(metric, **settings):
        try:
            check(metric)
        except MetricCheckError as err:
            raise MetricCheckError(f"{name} failed: {err}") from err


def parametrize_with_checks(metrics, **settings):
    """A ``pytest.mark.parametrize("metric, check", ...)`` over every metric and every check.

    Each case gets the id ``"<repr(metric)>-<check name>"``; the test body
    is ``check(metric)``::

        @parametrize_with_checks([NSMMetric(), WNNMMetric()])
        def test_metric_conforms(metric, check):
            check(metric)

    ``settings`` as for :func:`check_metric`.  Imports pytest when called.
    """
    import pytest

    cases = [
        pytest.param(metric, check, id=f"{metric!r}-{name}")
        for metric in metrics
        for name, check in metric_checks(metric, **settings)
    ]
    return pytest.mark.parametrize("metric, check", cases)
