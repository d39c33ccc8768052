"""Conformance checks for update rules and policies: the siblings of :func:`ibrl.core.check_metric`.

Each checker runs named checks, one per property of the contract in
:mod:`ibrl.core.protocols`, and raises :class:`~ibrl.core.CheckError`
``"<check name> failed: <what>"`` at the first that fails:

* :func:`check_update_rule` (an :class:`~ibrl.core.UpdateRule`):
  ``check_update_protocol`` (the methods, their signatures, ``validate``,
  ``clone``; for a :class:`~ibrl.core.protocols.Bindable` rule, the bound
  state's methods), ``check_update_writes_q_only`` (on random chains with
  episodes, eviction and the agent's extra suppressed-proposal call:
  returns None, changes nothing but ``Q`` values, which stay finite),
  ``check_update_determinism`` (clones agree bit for bit; a rule used on
  another chain first starts over), ``check_update_episode_reset``
  (after ``end_episode`` the rule learns as a fresh one would) and
  ``check_update_keeps_parameters_only`` (learning leaves the rule's
  attributes as they were: running state lives in the bound state);
* :func:`check_policy` (a :class:`~ibrl.core.Policy`):
  ``check_policy_protocol``, ``check_policy_greedy`` (a maximiser, with or
  without a context, ties included), ``check_policy_range`` (exploring
  draws are actions) and ``check_policy_seeding`` (same seed, same draws).

The object passed is a template: checks work on clones (``clone()``,
else ``copy.deepcopy``) and never change it.  The chains are those of
:func:`ibrl.core.check_metric` (:class:`ibrl.core.check.CheckSettings`);
the neighbourhoods a rule and a policy get are the ``k`` most similar held
instances under a simple hard match, pooled or per action, driven as
:class:`ibrl.agents.InstanceAgent` drives its parts (a rule through
:func:`~ibrl.core.protocols.bind_update`, bound to each chain once).  Agents have their
own checker, :func:`ibrl.core.check_agent`.
"""

from __future__ import annotations

import copy
import inspect
from typing import Any, Callable

import numpy as np

from ibrl.core.check import CheckError, CheckSettings, _feed, _fresh
from ibrl.core.protocols import (
    Bindable,
    BoundUpdate,
    Neighbourhood,
    Policy,
    PolicyContext,
    UpdateRule,
    Validating,
    bind_update,
    missing_methods,
)


# ---------------------------------------------------------------- shared helpers
def _check_methods(obj, protocol: type, calls: dict[str, tuple[int, tuple[str, ...]]]) -> None:
    """The methods of ``protocol`` exist and accept the calls ibrl makes: ``{name: (n positional, keyword names)}``."""
    missing = missing_methods(obj, protocol)
    if missing:
        raise CheckError(f"{type(obj).__name__} lacks {', '.join(missing)} of the {protocol.__name__} protocol")
    for name, (n_positional, keywords) in calls.items():
        try:
            signature = inspect.signature(getattr(obj, name))
        except (TypeError, ValueError):  # a builtin without a signature: nothing to check
            continue
        for args, kwargs in (((None,) * (n_positional + len(keywords)), {}),
                             ((None,) * n_positional, dict.fromkeys(keywords))):
            try:
                signature.bind(*args, **kwargs)
            except TypeError as exc:
                shown = ", ".join(["_"] * len(args) + [f"{k}=_" for k in kwargs])
                raise CheckError(f"{name}{signature} cannot be called as {name}({shown}), as ibrl calls it: "
                                 f"{exc}") from None


def _check_params(obj) -> None:
    """``validate()`` returns None; ``clone()`` (a Params object) gives a fresh object with equal parameters."""
    if isinstance(obj, Validating) and obj.validate() is not None:
        raise CheckError("validate() must return None")
    if callable(getattr(obj, "get_params", None)):
        params = obj.get_params()
        twin = _fresh(obj)
        if twin is obj or type(twin) is not type(obj) or twin.get_params() != params:
            raise CheckError(f"clone() does not give a fresh {type(obj).__name__} with the same parameters")


def _copy(obj):
    return _fresh(obj) if callable(getattr(obj, "get_params", None)) else copy.deepcopy(obj)


def _neighbourhood(chain, pooled: bool, k: int = 4) -> Neighbourhood:
    """The ``k`` held instances most similar to the newest (equal first feature; +1 per other equal feature).

    Pooled: the ``k`` best overall; per action: the ``k`` best among those whose next action was ``a``.
    Ties go to the most recent, scores are > 0, ids ascend within an action.
    """
    t, n_actions = chain.newest, chain.n_actions
    ids = np.arange(chain.start, t, dtype=np.int64)
    if ids.shape[0] == 0:
        empty = (np.empty(0, np.int64),) * n_actions, (np.empty(0),) * n_actions
        return Neighbourhood(*empty, pooled)
    feats, now = chain.features_buf[chain.slot_of(ids)], chain.features_buf[chain.slot_of(t)]
    same = feats == now
    keep = same[:, 0]
    ids, scores = ids[keep], 1.0 + same[keep, 1:].sum(axis=1).astype(np.float64)

    def best(sel):
        order = np.lexsort((ids[sel], scores[sel]))[-k:]
        chosen = np.sort(ids[sel][order])
        return chosen, scores[sel][np.searchsorted(ids[sel], chosen)]

    if pooled:
        a_ids, a_scores = best(np.ones(ids.shape[0], bool))
        return Neighbourhood((a_ids,) * n_actions, (a_scores,) * n_actions, True)
    following = chain.next_actions(ids)
    per = [best(following == a) for a in range(n_actions)]
    return Neighbourhood(tuple(p[0] for p in per), tuple(p[1] for p in per), False)


def _estimate(chain, nb: Neighbourhood) -> np.ndarray:
    q = np.zeros(chain.n_actions)
    for a in range(chain.n_actions):
        ids, scores = nb.members(a)
        held = ids >= chain.start
        if held.any():
            q[a] = float(scores[held] @ chain.q_buf[chain.slot_of(ids[held]), a]) / float(scores[held].sum())
    return q


def _run_rule(bound, stream, pooled: bool, suppressed_every: int = 7, observe=None) -> None:
    """Drive a rule bound to its chain (``bound``) as :class:`ibrl.agents.InstanceAgent` does over ``stream`` (episode ends: every other one terminal)."""
    chain, nb = bound.chain, None
    for step, item in enumerate(stream):
        ends = step + 1 == len(stream) or stream[step + 1][0] is None
        terminal = ends and chain.n_episodes % 2 == 1
        action, feats, reward = item
        if action is None:
            chain.begin_episode(feats)
        else:
            chain.append(action, feats, reward, terminal)
        previous, nb = nb, _neighbourhood(chain, pooled)
        q_now = _estimate(chain, nb)
        chain.q_buf[chain.slot_of(chain.newest)] = q_now
        if action is not None and previous is not None:
            calls = [(action, reward, q_now, terminal)]
            if step % suppressed_every == 0:  # the agent's learn_from_suppressed: one-step, terminal
                calls.append(((action + 1) % chain.n_actions, -1.0, np.zeros(chain.n_actions), True))
            for call in calls:
                before = observe(chain) if observe else None
                out = bound.update(previous, *call)
                if out is not None:
                    raise CheckError(f"step {step}: update returned {out!r}, not None")
                if observe:
                    observe(chain, before, f"step {step}, update{call[:2]}")
        if ends and action is not None:  # the agent calls it from step, when an episode ended
            before = observe(chain) if observe else None
            out = bound.end_episode()
            if out is not None:
                raise CheckError(f"step {step}: end_episode returned {out!r}, not None")
            if observe:
                observe(chain, before, f"step {step}, end_episode")


def _streams(settings: CheckSettings):
    for seed in settings.seeds:
        yield seed, settings.stream(np.random.default_rng(seed), settings.n_steps, episode_every=25)


# ---------------------------------------------------------------- update rules
def _bound(rule, chain):
    """``rule`` bound to ``chain`` as the agent binds it; CheckError unless the bound state is on ``chain``."""
    bound = bind_update(rule, chain)
    if getattr(bound, "chain", None) is not chain:
        raise CheckError(f"{type(rule).__name__}.bind(chain) returned a {type(bound).__name__} whose .chain is not the "
                         "chain it was bound to")
    return bound


def check_update_protocol(rule, settings: CheckSettings) -> None:
    """``update`` and ``end_episode`` exist and take ibrl's arguments (a bindable rule's: its bound state's); ``validate`` returns None; ``clone`` round-trips."""
    if isinstance(rule, Bindable):
        bound = _bound(_copy(rule), settings.chain(settings.seeds[0]))
        _check_methods(bound, BoundUpdate, {"update": (5, ()), "end_episode": (0, ())})
    else:
        _check_methods(rule, UpdateRule, {"update": (6, ()), "end_episode": (1, ())})
    _check_params(rule)


def check_update_writes_q_only(rule, settings: CheckSettings) -> None:
    """Each call returns None and changes only ``Q`` values, which stay finite (episodes, eviction, suppressed calls)."""
    others = ("actions_buf", "features_buf", "rewards_buf", "episodes_buf", "terminal_buf")

    def observe(chain, before=None, where=""):
        now = [getattr(chain, buf).copy() for buf in others]
        if before is None:
            return now
        for buf, a, b in zip(others, before, now):
            if not np.array_equal(a, b):
                raise CheckError(f"{where}: the rule changed chain.{buf}; it may write chain.q_buf only")
        if not np.isfinite(chain.q_buf).all():
            raise CheckError(f"{where}: chain.q_buf holds a value that is not finite")
        return None

    for seed, stream in _streams(settings):
        for capacity in (None, settings.capacity):
            for pooled in (True, False):
                where = f"seed {seed}, capacity {capacity}, {'global' if pooled else 'per_action'} pool"
                try:
                    _run_rule(_bound(_copy(rule), settings.chain(seed, capacity)), stream, pooled, observe=observe)
                except CheckError as exc:
                    raise CheckError(f"{where}, {exc}") from None


def check_update_determinism(rule, settings: CheckSettings) -> None:
    """Clones fed the same stream leave bit-identical ``Q``; a rule that learnt on another chain first starts over."""
    for seed, stream in _streams(settings):
        for pooled in (True, False):
            used = _copy(rule)
            _run_rule(_bound(used, settings.chain(seed + 1)), settings.stream(np.random.default_rng(seed + 7), 60),
                      pooled)
            runs = []
            for r in (_copy(rule), _copy(rule), used):
                chain = settings.chain(seed)
                _run_rule(_bound(r, chain), stream, pooled)
                runs.append(chain.q_buf)
            if not np.array_equal(runs[0], runs[1]):
                raise CheckError(f"seed {seed}: two clones fed the same stream wrote different Q values")
            if not np.array_equal(runs[0], runs[2]):
                raise CheckError(f"seed {seed}: a rule used on another chain first wrote other Q values than a "
                                 "fresh clone (state leaked between chains)")


def check_update_episode_reset(rule, settings: CheckSettings) -> None:
    """After ``end_episode`` the rule acts as a fresh clone would on the next episode (no per-episode state survives)."""
    for seed, stream in _streams(settings):
        starts = [j for j, item in enumerate(stream) if item[0] is None]
        if len(starts) < 2:
            continue
        cut = starts[-1]
        for pooled in (True, False):
            chain = settings.chain(seed)
            ran = _bound(_copy(rule), chain)
            _run_rule(ran, stream[:cut], pooled)
            twin = copy.deepcopy(chain)
            _run_rule(ran, stream[cut:], pooled)
            _run_rule(_bound(_copy(rule), twin), stream[cut:], pooled)
            if not np.array_equal(chain.q_buf, twin.q_buf):
                raise CheckError(f"seed {seed}: after end_episode the rule learnt the next episode differently "
                                 "from a fresh clone (per-episode state survived end_episode)")


def _same(a, b) -> bool:
    """Equal values: arrays element-wise, lists, tuples and dicts item by item."""
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return isinstance(a, np.ndarray) and isinstance(b, np.ndarray) and np.array_equal(a, b)
    if type(a) in (list, tuple) and type(b) is type(a):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    if type(a) is dict and type(b) is dict:
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    try:
        return bool(a == b)
    except Exception:  # a value without a plain equality: compared by identity
        return a is b


def check_update_keeps_parameters_only(rule, settings: CheckSettings) -> None:
    """Learning leaves the rule's attributes as they were: a rule is its parameters, its running state is its bound state's."""
    for seed, stream in _streams(settings):
        used = _copy(rule)
        before = copy.deepcopy(getattr(used, "__dict__", {}))
        _run_rule(_bound(used, settings.chain(seed)), stream, pooled=True)
        after = getattr(used, "__dict__", {})
        changed = sorted(set(before) ^ set(after)) or [k for k in before if not _same(before[k], after[k])]
        if changed:
            raise CheckError(f"seed {seed}: learning changed the rule's own attributes {', '.join(changed)}; keep "
                             "running state in the state bind(chain) returns (see ibrl.core.protocols.Bindable)")


UPDATE_CHECKS: tuple[Callable[[Any, CheckSettings], None], ...] = (
    check_update_protocol, check_update_writes_q_only, check_update_determinism, check_update_episode_reset,
    check_update_keeps_parameters_only,
)


# ---------------------------------------------------------------- policies
def _contexts(settings: CheckSettings, seed: int):
    """A few :class:`PolicyContext` objects on a random chain, pooled and per action."""
    chain = settings.chain(seed)
    for item in settings.stream(np.random.default_rng(seed), 40):
        _feed(chain, item)
    return [PolicyContext(chain, _neighbourhood(chain, pooled)) for pooled in (True, False)]


def _q_vectors(rng, n_actions: int):
    yield np.zeros(n_actions)
    yield np.full(n_actions, -3.5)
    for _ in range(20):
        q = rng.normal(size=n_actions)
        if n_actions > 1 and rng.random() < 0.5:
            q[rng.integers(n_actions)] = q.max()  # a tie at the top
        yield q


def _is_action(a, n: int) -> bool:
    return isinstance(a, (int, np.integer)) and not isinstance(a, (bool, np.bool_)) and 0 <= int(a) < n


def check_policy_protocol(policy, settings: CheckSettings) -> None:
    """``select(q, greedy, context)`` and ``seed(seed)`` exist as ibrl calls them; ``validate``/``clone`` as for rules."""
    _check_methods(policy, Policy, {"select": (1, ("greedy", "context")), "seed": (1, ())})
    _check_params(policy)


def check_policy_greedy(policy, settings: CheckSettings) -> None:
    """``select(q, True, context)`` is an int maximiser of ``q``, with a context or ``None``, ties included."""
    for seed in settings.seeds:
        p, rng = _copy(policy), np.random.default_rng(seed)
        p.seed(seed)
        for context in [None, *_contexts(settings, seed)]:
            for q in _q_vectors(rng, settings.n_actions):
                a = p.select(q.copy(), True, context)
                if not _is_action(a, len(q)) or q[int(a)] != q.max():
                    raise CheckError(f"seed {seed}: select(q={q.round(3).tolist()}, greedy=True) returned {a!r}, "
                                     "not an int index of a maximum")


def check_policy_range(policy, settings: CheckSettings) -> None:
    """Exploring selections (``greedy=False``, with a context) are ints in ``[0, len(q))``; one action works too."""
    for seed in settings.seeds:
        p, rng = _copy(policy), np.random.default_rng(seed)
        p.seed(seed)
        for context in _contexts(settings, seed):
            for q in _q_vectors(rng, settings.n_actions):
                a = p.select(q.copy(), False, context)
                if not _is_action(a, len(q)):
                    raise CheckError(f"seed {seed}: select(q, greedy=False) returned {a!r}, not an action of {len(q)}")
    one = _copy(policy)
    one.seed(0)
    chain = CheckSettings(n_actions=1, global_features=None).chain(1)
    chain.begin_episode(np.zeros(3, np.int64))
    a = one.select(np.array([0.5]), False, PolicyContext(chain, _neighbourhood(chain, True)))
    if not _is_action(a, 1):
        raise CheckError(f"with one action, select returned {a!r}")


def check_policy_seeding(policy, settings: CheckSettings) -> None:
    """``seed(s)`` makes the draws repeat: the same policy reseeded, and a clone seeded alike, select the same actions."""
    for seed in settings.seeds:
        contexts = _contexts(settings, seed)
        qs = list(_q_vectors(np.random.default_rng(seed), settings.n_actions))

        def draws(p):
            p.seed(seed)
            return [p.select(q.copy(), False, c) for c in contexts for q in qs]

        reseeded = _copy(policy)
        runs = [draws(reseeded), draws(reseeded), draws(_copy(policy))]
        if not runs[0] == runs[1] == runs[2]:
            raise CheckError(f"seed {seed}: after seed({seed}) the draws differ (reseeded or cloned policy)")


POLICY_CHECKS: tuple[Callable[[Any, CheckSettings], None], ...] = (
    check_policy_protocol, check_policy_greedy, check_policy_range, check_policy_seeding,
)


# ---------------------------------------------------------------- entry points
def _run(checks, obj, settings) -> None:
    for check in checks:
        try:
            check(obj, settings)
        except CheckError as err:
            raise CheckError(f"{check.__name__} failed: {err}") from err


def check_update_rule(rule, n_steps: int = 150, seeds=(0, 1), n_actions: int = 2, capacity: int = 40) -> None:
    """Run every update-rule check on ``rule``; raise CheckError ``"<check name> failed: <what>"`` at the first that fails.

    Parameters
    ----------
    rule:
        An :class:`~ibrl.core.UpdateRule` (e.g. a subclass of
        :class:`ibrl.agents.UpdateRuleBase`), used as a template: the checks
        run on clones.  Not modified.
    n_steps, seeds, n_actions, capacity:
        The random chains (as for :func:`ibrl.core.check_metric`): one per
        seed, ``n_steps`` instances with episodes of about 25, and the same
        with ``capacity`` (eviction).

    Raises
    ------
    CheckError
        Naming the check and what broke.  Whatever the rule raises itself
        propagates unchanged.
    """
    _run(UPDATE_CHECKS, rule, CheckSettings(n_steps=n_steps, seeds=tuple(seeds), n_actions=n_actions,
                                            capacity=capacity))


def check_policy(policy, seeds=(0, 1), n_actions: int = 3) -> None:
    """Run every policy check on ``policy`` (a template: checks run on clones); raise CheckError at the first that fails.

    ``n_actions``: the length of the action-value vectors; ``seeds``: the
    seeds the policy is seeded with.  Raises CheckError
    ``"<check name> failed: <what>"``; what the policy raises itself
    propagates.
    """
    _run(POLICY_CHECKS, policy, CheckSettings(seeds=tuple(seeds), n_actions=n_actions))
