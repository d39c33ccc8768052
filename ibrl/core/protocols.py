"""The small protocols ibrl's boxes implement (the boxes of the diagram atop docs/concepts.md).

Each protocol is a structural type: any object with these methods works.
Implementations store their constructor arguments unchanged (scikit-learn
style) so Hydra can build them from ``_target_`` and ``get_params`` can list
them.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    from ibrl.core.chain import InstanceChain


@runtime_checkable
class Metric(Protocol):
    """A history metric: scores every stored instance against the newest one.

    ``scores(chain)`` returns a float64 array of length ``len(chain) - 1``
    whose entry ``j`` is ``d(chain.start + j, t)`` for the newest instance
    ``t``; entries are >= 0 and 0 where nothing matches, exact whenever
    called.
    ``sparse_scores(chain)`` returns ``(positions, scores)`` of the non-zero
    entries only, positions ascending and indexing the array ``scores`` would
    return.  ``reference_scores(chain)`` computes the same vector by the
    brute-force recursion, walking histories back (used by tests and
    :func:`ibrl.core.check_metric`).  ``include_current`` says which reading
    of the match is scored, ``validate()`` checks the parameters.

    The easy way to implement it is to subclass
    :class:`ibrl.metrics.HistoryMetric` and write its two abstract methods,
    ``advance`` (one step of the recurrence) and ``reference_score`` (one
    pair, the slow way): the metric is then :class:`Bindable`, its running
    state on a chain a separate object that the chain keeps current, and
    ``scores(chain)`` reads that state.  :func:`ibrl.core.check_metric`
    proves a metric conforms.
    """

    #: ``True``: the newest observation takes part in the match, ``d(i, t)``.
    #: ``False``: the paper's literal indices, ``d'(i, t) = d(i-1, t-1)``
    #: (0 where ``i`` or ``t`` opens an episode).
    include_current: bool

    def validate(self) -> None:
        """Raise ConfigError naming the first invalid parameter; return None if all are valid.

        Metrics built on :class:`ibrl.metrics.HistoryMetric` run it at
        construction; agents call it again when they are built.  Checks that
        need a chain (e.g. feature indices against its width) happen when
        the metric first meets the chain, and raise ConfigError too.
        """
        ...

    def scores(self, chain: InstanceChain) -> np.ndarray:
        """Score every held instance but the newest against the newest.

        Parameters
        ----------
        chain:
            The chain; its newest instance ``t = chain.newest`` is the one
            matched.  A :class:`Bindable` metric reads its state bound to
            the chain (bound on the first call); a metric without ``bind``
            keeps its own state and is asked after every append.

        Returns
        -------
        np.ndarray
            float64, shape ``(max(len(chain) - 1, 0),)``: entry ``j`` is
            ``d(chain.start + j, t)``, finite and >= 0, 0 where nothing
            matches.

        Raises
        ------
        ConfigError
            On first use with a chain, if the metric's parameters do not fit
            it (invalid parameters raise at construction, from ``validate``).
        """
        ...

    def sparse_scores(self, chain: InstanceChain) -> tuple[np.ndarray, np.ndarray]:
        """The non-zero entries of :meth:`scores`, without the dense vector.

        Returns
        -------
        positions : np.ndarray
            int64, shape ``(m,)``, strictly ascending: indices into the
            vector :meth:`scores` would return (time id
            ``chain.start + position``).
        values : np.ndarray
            float64, shape ``(m,)``, all > 0: the scores at those positions.

        Raises
        ------
        ConfigError
            As :meth:`scores`.
        """
        ...

    def reference_scores(self, chain: InstanceChain) -> np.ndarray:
        """The vector :meth:`scores` returns, by the recursion as written (slow).

        Walks both histories back for every candidate, O(N·L); keeps no
        state.  Used by the tests and :func:`ibrl.core.check_metric` as the
        reference the fast path must equal.

        Returns
        -------
        np.ndarray
            float64, shape ``(max(len(chain) - 1, 0),)``, as :meth:`scores`.
        """
        ...


class Neighbourhood:
    """The neighbours of one instance, per action.

    ``ids[a]`` are chain time ids (int64) of the neighbours that vote on
    action ``a`` and ``scores[a]`` their similarity scores (float64, > 0).
    With a global pool (``pooled``) every action shares the same arrays.

    Built as ``Neighbourhood(ids, scores, pooled)`` from the per-action
    tuples, or by :meth:`from_flat` from one flat array per field (what the
    compiled top-K path returns), in which case the tuples are made only
    when ``ids`` or ``scores`` is read: the hot path reads :meth:`members`
    and :meth:`flat`, which slice nothing they do not need.  Read only.
    """

    __slots__ = ("pooled", "_ids", "_scores", "_flat")

    def __init__(self, ids: tuple[np.ndarray, ...], scores: tuple[np.ndarray, ...], pooled: bool):
        self._ids = tuple(ids)
        self._scores = tuple(scores)
        self.pooled = pooled
        self._flat = None

    @classmethod
    def from_flat(cls, ids: np.ndarray, scores: np.ndarray, bounds, pooled: bool, n_actions: int) -> Neighbourhood:
        """Action ``a``'s neighbours are ``ids[bounds[a]:bounds[a + 1]]`` (``pooled``: all of ``ids``, for every action).

        ``bounds``: ``n_actions + 1`` non-decreasing ints from 0 (``pooled``: ``[0, len(ids)]``), kept as a tuple.
        """
        nb = cls.__new__(cls)
        nb._ids = nb._scores = None
        nb.pooled = pooled
        nb._flat = (ids, scores, tuple(bounds), n_actions)
        return nb

    def _tuples(self) -> None:
        ids, scores, bounds, n_actions = self._flat
        if self.pooled:
            self._ids, self._scores = (ids,) * n_actions, (scores,) * n_actions
        else:
            self._ids = tuple([ids[lo:hi] for lo, hi in zip(bounds, bounds[1:])])
            self._scores = tuple([scores[lo:hi] for lo, hi in zip(bounds, bounds[1:])])

    @property
    def ids(self) -> tuple[np.ndarray, ...]:
        """Per action, the neighbours' time ids (int64)."""
        if self._ids is None:
            self._tuples()
        return self._ids

    @property
    def scores(self) -> tuple[np.ndarray, ...]:
        """Per action, the neighbours' scores (float64, > 0), aligned with :attr:`ids`."""
        if self._scores is None:
            self._tuples()
        return self._scores

    def members(self, action: int) -> tuple[np.ndarray, np.ndarray]:
        """``(ids[action], scores[action])`` without building the per-action tuples."""
        flat = self._flat
        if flat is None:
            return self._ids[action], self._scores[action]
        if self.pooled:
            return flat[0], flat[1]
        lo, hi = flat[2][action], flat[2][action + 1]
        return flat[0][lo:hi], flat[1][lo:hi]

    def flat(self) -> tuple[np.ndarray, np.ndarray, tuple[int, ...]]:
        """``(ids, scores, bounds)``: every action's neighbours in one array, action ``a``'s at ``bounds[a]:bounds[a + 1]``.

        Free for a per-action neighbourhood built by :meth:`from_flat`;
        otherwise (and for a pooled one, whose arrays then appear once per
        action) the arrays are concatenated.
        """
        flat = self._flat
        if flat is not None and not self.pooled:
            return flat[0], flat[1], flat[2]
        ids, scores = self.ids, self.scores
        bounds = [0]
        for a_ids in ids:
            bounds.append(bounds[-1] + a_ids.shape[0])
        if not ids:
            return np.empty(0, np.int64), np.empty(0), tuple(bounds)
        return np.concatenate(ids), np.concatenate(scores), tuple(bounds)

    @property
    def n_actions(self) -> int:
        """Number of actions (``len(ids)``), the chain's ``n_actions``."""
        return len(self.ids) if self._flat is None else self._flat[3]

    def __getstate__(self) -> dict:
        return {"ids": self.ids, "scores": self.scores, "pooled": self.pooled}

    def __setstate__(self, state: dict) -> None:
        self.__init__(state["ids"], state["scores"], state["pooled"])

    def __repr__(self) -> str:
        return f"Neighbourhood(ids={self.ids!r}, scores={self.scores!r}, pooled={self.pooled!r})"


@runtime_checkable
class Selector(Protocol):
    """Chooses neighbours from a metric's sparse scores.

    ``select(chain, positions, scores)`` gets the output of
    ``Metric.sparse_scores`` for the newest instance and returns a
    :class:`Neighbourhood`: the ``k`` largest scores (ties towards the most
    recent instance), either overall (``pool="global"``) or separately among
    the instances whose next action was ``a`` (``pool="per_action"``).
    """

    def select(self, chain: InstanceChain, positions: np.ndarray, scores: np.ndarray) -> Neighbourhood:
        """The neighbours of the newest instance of ``chain``.

        Parameters
        ----------
        chain:
            The chain the scores were computed on.
        positions:
            int64, shape ``(m,)``, ascending: offsets from ``chain.start``,
            as returned by :meth:`Metric.sparse_scores`.
        scores:
            float64, shape ``(m,)``, > 0: the scores at ``positions``.

        Returns
        -------
        Neighbourhood
            Time ids (not positions) and scores, ``chain.n_actions``
            entries; at most ``k`` neighbours per action, none with score 0.
        """
        ...


@runtime_checkable
class Estimator(Protocol):
    """Turns a neighbourhood into action values for the newest instance.

    ``estimate(chain, neighbourhood)`` returns a float64 vector of length
    ``chain.n_actions``; an action with no neighbours gets the estimator's
    fallback value.
    """

    def estimate(self, chain: InstanceChain, neighbourhood: Neighbourhood) -> np.ndarray:
        """Action values ``Q(s_t, ·)`` of the newest instance from its neighbours.

        Parameters
        ----------
        chain:
            Read only: the neighbours' values ``chain.q_buf[chain.slot_of(ids)]``.
        neighbourhood:
            As returned by :meth:`Selector.select` for the newest instance.

        Returns
        -------
        np.ndarray
            float64, shape ``(chain.n_actions,)``; the fallback value for an
            action without neighbours.  The agent stores it as the newest
            instance's own ``Q`` row.
        """
        ...


@runtime_checkable
class UpdateRule(Protocol):
    """Learns from one transition by changing stored action values ``chain.q``.

    ``update(chain, previous, action, reward, q_now, terminal)`` is called
    after the transition from instance ``t-1`` into the newest instance
    ``t``: ``previous`` is the neighbourhood found at ``t-1``, ``action`` the
    action actually executed, ``reward`` the reward received, ``q_now`` the
    estimate for ``t`` and ``terminal`` whether ``t`` ends the episode (no
    bootstrap).  It writes into ``chain.q`` in place and returns nothing.

    ``end_episode(chain)`` is called once when an episode ends (terminated
    or truncated), after that episode's last ``update``, and only while the
    agent learns: rules that keep per-episode state (a replay buffer,
    eligibility traces) use it and clear that state.  Rules without
    per-episode state inherit the no-op of
    :class:`ibrl.agents.updates.UpdateRuleBase`.

    ``update`` may be called a second time for the same newest instance:
    with the experiment option ``arbiter.penalise_proposal`` the agent
    credits a vetoed proposal as an extra, terminal one-step transition
    from ``t-1`` (:meth:`ibrl.agents.InstanceAgent.learn_from_suppressed`).
    Rules with per-episode state treat such a call as that one-step update
    only (it is not a step of the episode).
    """

    def update(
        self,
        chain: InstanceChain,
        previous: Neighbourhood,
        action: int,
        reward: float,
        q_now: np.ndarray,
        terminal: bool,
    ) -> None:
        """Change ``chain.q_buf`` in place for the transition ``t-1 -> t``; returns None.

        Parameters
        ----------
        chain:
            The chain, whose newest instance ``t`` was just appended.
        previous:
            The neighbourhood found at ``t-1`` (the instances that voted for
            the action taken).
        action:
            The action actually executed, an int in ``[0, chain.n_actions)``
            (the arbiter's, when a reflex overrode the learner).
        reward:
            ``r_t``, a finite float (the learner's reward: the reflex penalty
            on a step the reflex took).
        q_now:
            float64, shape ``(chain.n_actions,)``: the estimate ``Q(s_t, ·)``.
        terminal:
            Whether ``t`` terminated its episode: the target is then ``r_t``
            alone (no bootstrap).
        """
        ...

    def end_episode(self, chain: InstanceChain) -> None:
        """The episode whose last instance is ``chain.newest`` ended; returns None.

        Called after the episode's last :meth:`update`, only while learning.
        May change ``chain.q_buf`` in place (an episode replay does) and must
        leave the rule ready for a new episode (per-episode state cleared).
        """
        ...


class PolicyContext:
    """What an instance-based agent knows about the newest instance, for a policy.

    ``chain`` is the agent's chain (read only) and ``neighbourhood`` the
    neighbours found for its newest instance (the ones ``q`` was estimated
    from).  Policies that only look at ``q`` ignore it.  (A slotted class,
    not a dataclass: one is made every step.)
    """

    __slots__ = ("chain", "neighbourhood")

    def __init__(self, chain: InstanceChain, neighbourhood: Neighbourhood):
        self.chain = chain
        self.neighbourhood = neighbourhood

    def __getstate__(self) -> dict:
        return {"chain": self.chain, "neighbourhood": self.neighbourhood}

    def __setstate__(self, state: dict) -> None:
        self.__init__(state["chain"], state["neighbourhood"])

    def __repr__(self) -> str:
        return f"PolicyContext(chain={self.chain!r}, neighbourhood={self.neighbourhood!r})"


@runtime_checkable
class Policy(Protocol):
    """Picks an action from action values.

    ``select(q, greedy, context)`` returns an int in ``[0, len(q))``; with
    ``greedy=True`` it returns a maximiser of ``q`` (ties broken by the
    policy's own generator) and ignores ``context``: exploration bonuses
    shape training, never the greedy evaluation.  ``context`` is a
    :class:`PolicyContext` when an :class:`ibrl.agents.InstanceAgent`
    calls, ``None`` from agents without a chain (``WindowQ``); a policy that
    needs it raises ConfigError when it is missing.  ``seed(seed)`` resets
    the generator; ``get_state``/``set_state`` capture it for checkpoints.
    """

    def select(self, q: np.ndarray, greedy: bool = False, context: PolicyContext | None = None) -> int:
        """An action for the action values ``q``.

        Parameters
        ----------
        q:
            float64, shape ``(n_actions,)``, ``n_actions >= 1``.
        greedy:
            ``True``: a maximiser of ``q`` (no exploration, ``context`` unused).
        context:
            The chain and the newest instance's neighbourhood, or ``None``.

        Returns
        -------
        int
            An action in ``[0, len(q))``, drawn with the policy's generator.
        """
        ...

    def seed(self, seed: int | None) -> None:
        """Reset the policy's generator (``None``: fresh OS entropy)."""
        ...


@runtime_checkable
class Behaviour(Protocol):
    """A layer of the subsumption arbiter.

    ``propose(obs, info)`` looks at the raw environment observation and the
    ``info`` dict of the last step and returns an action to take over, or
    ``None`` to abstain.  ``name`` identifies the layer in reports.
    """

    name: str

    def propose(self, obs: Any, info: dict) -> int | None:
        """An action to take over with, or ``None`` to abstain.

        Parameters
        ----------
        obs:
            The raw environment observation (not encoded).
        info:
            The ``info`` dict of the last ``reset``/``step`` (the Khepera's
            reflex reads ``info["proximity"]``); a behaviour that finds no
            reading it needs abstains.

        Returns
        -------
        int or None
            An action of the env's ``Discrete`` action space, or ``None``.
        """
        ...


@runtime_checkable
class Agent(Protocol):
    """What the experiment loop drives (gymnasium style).

    ``begin_episode(obs, info=None)`` starts an episode and returns the
    first action; ``step(obs, reward, terminated, truncated,
    executed_action=None, info=None)`` records the transition caused by
    ``executed_action`` (the action the environment actually received,
    which an arbiter may have substituted; ``None`` means the agent's own
    proposal) and returns the next action (ignored after the episode ended).
    The loop passes every agent the env's ``info`` dict by keyword (hand-coded
    behaviours read raw sensors there; learners may ignore it).  ``greedy``
    switches exploration off; ``learning`` switches updates off.
    """

    greedy: bool
    learning: bool

    def begin_episode(self, obs: Any, info: dict | None = None) -> int:
        """Start an episode at observation ``obs`` and ``info`` (from ``env.reset``); returns the first action.

        Raises
        ------
        ObservationError
            If ``obs`` is not in the agent's observation space.
        """
        ...

    def step(
        self,
        obs: Any,
        reward: float,
        terminated: bool,
        truncated: bool,
        executed_action: int | None = None,
        info: dict | None = None,
    ) -> int:
        """Record one transition (the values ``env.step`` returned) and return the next action.

        Parameters
        ----------
        obs, reward, terminated, truncated:
            As returned by ``env.step``; ``reward`` must be finite.
        executed_action:
            The action the env received, if not the agent's last proposal
            (``None``: the proposal).
        info:
            The ``info`` dict ``env.step`` returned (``None``: none).

        Returns
        -------
        int
            The next action, in ``[0, n_actions)``; after ``terminated`` or
            ``truncated`` it is ignored and the next call must be
            :meth:`begin_episode`.

        Raises
        ------
        InvalidInstanceError
            If no episode is running, ``executed_action`` is not an action
            of the space, or ``reward`` is not a finite number.
        ObservationError
            If ``obs`` is not in the agent's observation space.
        """
        ...


# ------------------------------------------------------------------ optional capabilities
#
# What a box may offer beyond its protocol.  Each capability is a small
# structural type: an object has it when it has the method (no subclassing
# needed, so plugins get it by writing the method).  Agents resolve the
# capabilities of their parts once, when they are built (and again when a
# state file or a copy rebuilds them), never on the step path; the
# conformance checks (:func:`ibrl.core.check_metric`,
# :func:`ibrl.core.check_update_rule`, :func:`ibrl.core.check_policy`,
# :func:`ibrl.core.check_agent`) call each declared one and check its answer.


@runtime_checkable
class Validating(Protocol):
    """A part that checks its own parameters (every built-in part does).

    :class:`ibrl.agents.InstanceAgent` calls ``validate()`` on each of its
    parts when it is built; a part without the method is taken as valid.
    """

    def validate(self) -> None:
        """Raise ConfigError naming the first invalid parameter; return None if all are valid."""
        ...


@runtime_checkable
class Bindable(Protocol):
    """A part whose running state on a chain is a separate object: the part is its parameters, ``bind(chain)`` its state.

    A metric (every :class:`ibrl.metrics.HistoryMetric`): ``bind(chain)``
    returns its state, registered with the chain, which calls its ``push()``
    right after every append; the state answers ``sparse_scores()`` and
    ``scores()`` (no arguments: the chain's newest instance), as
    :meth:`Metric.sparse_scores` and :meth:`Metric.scores` do.

    An update rule that remembers the running episode (replay, traces,
    pending returns: :class:`ibrl.agents.updates_chain.EpisodicUpdate`):
    ``bind(chain)`` returns its memory on that chain, a :class:`BoundUpdate`.

    :class:`ibrl.agents.InstanceAgent` binds its metric and its update rule
    once, when it is built, owns the states and saves them with its
    checkpoints; a part without ``bind`` is asked with the chain instead
    (:class:`MetricOnChain`, :class:`UpdateOnChain`).
    """

    def bind(self, chain: InstanceChain) -> Any:
        """The part's running state on ``chain``."""
        ...


def bind_metric(metric: Any, chain: InstanceChain) -> Any:
    """``metric.bind(chain)`` for a :class:`Bindable` metric, else a :class:`MetricOnChain` that asks the metric with the chain."""
    return metric.bind(chain) if isinstance(metric, Bindable) else MetricOnChain(metric, chain)


class MetricOnChain:
    """The stand-in for a bound state of a metric that implements only :class:`Metric`: it asks the metric with the chain.

    Such a metric keeps its own running state (it is asked after every
    append); this gives callers one interface for both kinds.
    """

    def __init__(self, metric: Any, chain: InstanceChain):
        self.metric, self.chain = metric, chain

    def sparse_scores(self) -> tuple[np.ndarray, np.ndarray]:
        return self.metric.sparse_scores(self.chain)

    def scores(self) -> np.ndarray:
        return self.metric.scores(self.chain)


@runtime_checkable
class BoundUpdate(Protocol):
    """An update rule bound to one chain: the :class:`UpdateRule` calls without the chain.

    What :func:`bind_update` returns, and what :class:`ibrl.agents.InstanceAgent`
    calls on its step path: ``update(previous, action, reward, q_now,
    terminal)`` and ``end_episode()``, with the meaning of
    :meth:`UpdateRule.update` and :meth:`UpdateRule.end_episode` on the
    bound chain.
    """

    def update(self, previous: Neighbourhood, action: int, reward: float, q_now: np.ndarray, terminal: bool) -> None:
        """:meth:`UpdateRule.update` on the bound chain."""
        ...

    def end_episode(self) -> None:
        """:meth:`UpdateRule.end_episode` on the bound chain."""
        ...


def bind_update(rule: Any, chain: InstanceChain) -> BoundUpdate:
    """``rule.bind(chain)`` for a :class:`Bindable` rule, else an :class:`UpdateOnChain` that calls the rule with the chain."""
    return rule.bind(chain) if isinstance(rule, Bindable) else UpdateOnChain(rule, chain)


class UpdateOnChain:
    """The bound form of an update rule without running state (:class:`UpdateRule` only): it calls the rule with the chain."""

    def __init__(self, rule: Any, chain: InstanceChain):
        self.rule, self.chain = rule, chain

    def update(self, previous: Neighbourhood, action: int, reward: float, q_now: np.ndarray, terminal: bool) -> None:
        self.rule.update(self.chain, previous, action, reward, q_now, terminal)

    def end_episode(self) -> None:
        self.rule.end_episode(self.chain)


@runtime_checkable
class TopKCapable(Protocol):
    """A bound metric state with an exact shortcut to the neighbours of the newest instance.

    ``top_k(k, pool)`` returns exactly the :class:`Neighbourhood`
    that ``TopKSelector(k, pool).select(chain, *state.sparse_scores())``
    returns (ids, scores, order, ties towards the most recent), or ``None``
    to decline for this call (the agent then scores and selects).  The
    hard-match metrics' bound states have it
    (:class:`ibrl.metrics.top_k_path.HardMatchState`: a suffix index), and
    window_rbf's (:class:`ibrl.metrics.window_kernel.WindowRBFState`: the
    radius index asked for a smaller radius first).  Used
    by :class:`ibrl.agents.InstanceAgent` when its selector is
    :class:`TopKRequesting`.
    """

    def top_k(self, k: int, pool: str) -> Neighbourhood | None:
        """The ``k`` nearest of ``pool`` (``"global"`` or ``"per_action"``), or ``None`` to decline."""
        ...


@runtime_checkable
class TopKRequesting(Protocol):
    """A selector whose choice is "the ``k`` largest scores of a pool", so a :class:`TopKCapable` metric can stand in.

    ``top_k_request()`` returns ``(k, pool)``, the arguments of the
    metric's ``top_k`` that give what :meth:`Selector.select` would, or
    ``None`` when it chooses otherwise (a subclass that overrides
    ``select``).  The answer depends on the selector's parameters only.
    Provided by :class:`ibrl.agents.TopKSelector`.
    """

    def top_k_request(self) -> tuple[int, str] | None:
        """``(k, pool)`` for ``metric.top_k``, or ``None``."""
        ...


@runtime_checkable
class ChainChecking(Protocol):
    """A metric whose parameters must fit the chain (wnnm: its global features are the chain's).

    ``check_chain(chain)`` raises ConfigError naming the parameter when they
    do not; :class:`ibrl.agents.InstanceAgent` calls it once, on its new
    chain, when it is built.
    """

    def check_chain(self, chain: InstanceChain) -> None:
        """Raise ConfigError if the parameters do not fit ``chain``; return None."""
        ...


@runtime_checkable
class MemoryAccounting(Protocol):
    """A part or agent that reports the bytes its numpy state holds.

    ``nbytes()`` returns an int >= 0 (the arrays' ``nbytes``, not Python
    overhead).  Metrics with an index and agents with a memory provide it;
    :meth:`ibrl.agents.InstanceAgent.nbytes` adds its metric's, if the
    metric has it, to its chain's.
    """

    def nbytes(self) -> int:
        """Bytes held by numpy arrays, >= 0."""
        ...


@runtime_checkable
class SuppressedLearner(Protocol):
    """An agent that can be told a proposal of its own was vetoed by a reflex layer.

    ``learn_from_suppressed(action, reward)``, called right after
    :meth:`Agent.step`, credits the vetoed ``action`` from the previous
    instance as a terminal transition with ``reward`` (the reflex penalty);
    a no-op while the agent does not learn.  The experiment loop calls it
    with ``arbiter.penalise_proposal`` (:func:`ibrl.experiment.episode.play_step`).
    Provided by :class:`ibrl.agents.InstanceAgent`, the window and tabular
    Q baselines and :class:`ibrl.agents.MFECAgent`.
    """

    def learn_from_suppressed(self, action: int, reward: float) -> None:
        """Credit the vetoed ``action`` with ``reward``; returns None."""
        ...


@runtime_checkable
class NeighbourhoodDiagnosing(Protocol):
    """An agent that can say how pure the neighbourhood of its newest instance is (aliasing analysis).

    ``neighbourhood_diagnostics()`` returns ``{"purity": float,
    "distinct_states": int, "neighbours": int}`` from the true states the
    env reported in ``info["true_state"]`` (NaN purity when there are none).
    The evaluation loop records it per step.  Provided by
    :class:`ibrl.agents.InstanceAgent`.
    """

    def neighbourhood_diagnostics(self) -> dict:
        """Purity, distinct true states and size of the newest instance's neighbourhood."""
        ...


def protocol_methods(protocol: type) -> tuple[str, ...]:
    """The public method names ``protocol`` declares (its protocol bases' included), in declaration order."""
    names: list[str] = []
    for cls in reversed(protocol.__mro__):
        if cls is object or cls is Protocol or not getattr(cls, "_is_protocol", False):
            continue
        for name, value in vars(cls).items():
            if not name.startswith("_") and callable(value) and name not in names:
                names.append(name)
    return tuple(names)


def missing_methods(obj: Any, protocol: type) -> list[str]:
    """The methods of ``protocol`` that ``obj`` lacks or has as something not callable (empty: it conforms)."""
    return [name for name in protocol_methods(protocol) if not callable(getattr(obj, name, None))]
