"""The public contract of history metrics, and the bookkeeping every metric shares.

Every metric scores each stored instance ``i < t`` against the newest
instance ``t`` by a shift recurrence::

    d_t[i] = cond(i, t) * (w(i, t) + d_{t-1}[i-1])

with ``d_{t-1}[i-1]`` taken as 0 when ``i`` or ``t`` opens its episode.

What a metric author writes
---------------------------
Subclass :class:`HistoryMetric`; ``__init__`` only stores its arguments
under their own names (the metric is its parameters: a *spec*, stateless
and clone-safe), and two methods are abstract:

* :meth:`HistoryMetric.advance` ``(chain, t, prev_ids, prev_scores) ->
  (ids, scores)``: one step of the recurrence, from ``d_{t-1}`` (the
  previous step's return value) to ``d_t``;
* :meth:`HistoryMetric.reference_score` ``(chain, i, t) -> float``: the same
  ``d(i, t)`` the slow way, walking both histories back; the reference the
  fast path is checked against.

A metric whose step needs per-chain scratch (a hash index, buffers) returns
it from :meth:`HistoryMetric.start_chain` and takes it as a fifth argument,
``advance(chain, t, prev_ids, prev_scores, scratch)`` (the built-in hard-match
metrics do; the base reads the signature once per class).  Optional:
:meth:`HistoryMetric.validate` (parameter checks, run at construction),
:meth:`HistoryMetric.scores_are_positive` (a speed hint) and
:meth:`HistoryMetric.query_advance` (the recurrence for a rollout's instance
against a frozen chain, read only: what ``agent.predict`` and evaluation use;
the default walks the twin chain with ``reference_score``, correct but slow).

Bound state
-----------
``state = metric.bind(chain)`` gives the metric's running state on one
chain, a :class:`HistoryState`: ``d_t`` and ``d_{t-1}`` of the newest
instance and the scratch.  Binding replays the instances the chain holds;
from then on the chain pushes each new instance into it right after the
append (:meth:`HistoryState.push`), so the state is always current: nothing
catches up lazily and it cannot fall behind an evicting chain.  It answers
``state.sparse_scores()``, ``state.scores()`` and, for a rollout, the
read-only ``state.start_query()`` / ``state.query(...)`` (a
:class:`HistoryQuery` reads the bound state as it is, frozen).  An agent
owns its chain and its bound states, and its checkpoints store them.
``metric.scores(chain)`` and ``metric.sparse_scores(chain)`` are short for
``metric.bound_to(chain).scores()``: the state :meth:`HistoryMetric.bind`
bound to ``chain`` (an agent's: no work beyond the read), else a one-off
state bound on the first call (replaying the chain), pushed by the chain
while the metric object lives and released with it.

What the base does
------------------
* the bound state (above) and ``reference_scores``: the brute-force vector,
  from ``reference_score``;
* the ``include_current`` switch.  ``True`` (default): the newest
  observation takes part in the match, ``d(i, t)`` as above.  ``False``: the
  paper's literal indices, ``d'(i, t) = d(i-1, t-1)`` (0 if ``i`` or ``t``
  opens an episode): the match is on the histories *leading to* the two
  instances.  ``advance`` and ``reference_score`` always compute ``d``; the
  base derives ``d'``;
* validation at construction: every subclass's ``__init__`` is wrapped so
  that ``validate()`` runs once it returns, so a bad parameter raises
  ConfigError when the metric is built (a check that needs the chain, such
  as wnnm's global features, runs in ``start_chain``).

Eviction.  On a chain with a ``capacity``, the oldest instances leave the
candidate set, but what was already folded into the running scores of the
instances that remain is kept: a held instance's score equals its score in
the same chain without a capacity.  That keeps eviction O(1) and makes the
reference for an evicting chain "the reference on its unbounded twin".  A
state bound to the chain sees every instance before it is evicted; a state
bound to a chain whose start was already evicted treats the held window as
the whole history.
"""

from __future__ import annotations

import abc
import copy
import functools
import inspect
import weakref

import numpy as np

from ibrl.core.chain import twin_chain
from ibrl.core.errors import ConfigError, MetricStateError
from ibrl.core.params import Params, pop_private
from ibrl.core.protocols import MemoryAccounting
from ibrl.core.state_io import state_class

_EMPTY_IDS = np.empty(0, dtype=np.int64)
_EMPTY_VALS = np.empty(0, dtype=np.float64)


def _check_flag(metric, name: str) -> None:
    """ConfigError naming ``name`` unless the metric's parameter ``name`` is a bool."""
    value = getattr(metric, name)
    if not isinstance(value, (bool, np.bool_)):
        raise ConfigError(f"{type(metric).__name__}: {name} must be True or False, got {value!r}")


def _is_number(value) -> bool:
    """Whether ``value`` is a real number (bools are not)."""
    return not isinstance(value, (bool, np.bool_)) and isinstance(value, (int, float, np.integer, np.floating))


class HistoryQuery:
    """The query side of a match: a rollout's own history, scored against a frozen chain without changing it.

    Made by :meth:`HistoryMetric.start_query` and advanced by
    :meth:`HistoryMetric.query`, one instance at a time.  It holds what the
    recurrence needs from the rollout (``d_{q,t}`` and ``d_{q,t-1}`` over
    the frozen chain's time ids, the last few instances of the rollout's
    episode, a metric's own ``carry``) and nothing of the chain's memory.
    ``t`` is the newest query instance's time id in the *twin chain*: the
    frozen chain with the rollout's episode appended after it
    (``chain.end`` for the episode's first instance).
    """

    __slots__ = ("uid", "end", "keep", "episode", "t", "cur_ids", "cur_vals", "prev_ids", "prev_vals", "carry")

    def __init__(self, chain, keep: int | None):
        self.uid, self.end = chain.uid, chain.end  # the memory this query reads
        self.keep = keep  # instances of the episode kept (None: all of them)
        self.episode: list = []  # (action, features, reward) of the rollout's episode, oldest first
        self.t = -1
        self.cur_ids, self.cur_vals = _EMPTY_IDS, _EMPTY_VALS
        self.prev_ids, self.prev_vals = _EMPTY_IDS, _EMPTY_VALS
        self.carry = None

    @property
    def newest(self) -> tuple:
        """``(action, features, reward)`` of the newest query instance."""
        return self.episode[-1]

    def push(self, action: int, features: np.ndarray, reward: float) -> None:
        if action == -1:  # a new episode: nothing carries over
            self.episode, self.t, self.carry = [], self.end, None
            self.cur_ids, self.cur_vals = _EMPTY_IDS, _EMPTY_VALS
        elif not self.episode:
            raise MetricStateError("HistoryQuery: the first instance of a query must open an episode (action -1)")
        else:
            self.t += 1
        self.episode.append((int(action), features, float(reward)))
        if self.keep is not None and len(self.episode) > self.keep:
            del self.episode[0]
        self.prev_ids, self.prev_vals = self.cur_ids, self.cur_vals


def _validating(init):
    """``init`` followed by ``self.validate()``, once, when ``init`` is the ``__init__`` of the object's own class.

    A subclass's ``__init__`` that calls ``super().__init__(...)`` runs the
    parent's wrapped ``__init__`` first; that one sees it is not the
    outermost and leaves validation to the subclass's, which runs it after
    every argument is stored.  ``functools.wraps`` keeps the signature, so
    ``inspect.signature``, ``get_params`` and Hydra see the real parameters.
    """

    @functools.wraps(init)
    def __init__(self, *args, **kwargs):
        init(self, *args, **kwargs)
        if type(self).__init__ is __init__:
            self.validate()

    __init__._validates_after = True
    return __init__


def _takes_scratch(advance) -> bool:
    """Whether ``advance`` takes the fifth argument ``scratch`` (read once per class)."""
    params = [p for p in inspect.signature(advance).parameters.values()
              if p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD)]
    return len(params) >= 6  # self, chain, t, prev_ids, prev_scores, scratch


class HistoryMetric(Params, metaclass=abc.ABCMeta):
    """Base class of history metrics: implement :meth:`advance` and :meth:`reference_score`.

    A metric is its parameters (``get_params``/``clone``/``repr`` from the
    constructor's signature); its running state on a chain is the
    :class:`HistoryState` that :meth:`bind` returns.  It provides the
    :class:`~ibrl.core.Metric` protocol (``scores``, ``sparse_scores``,
    ``reference_scores``, ``validate``, ``include_current``) and
    :meth:`bind`.
    """

    #: Whether :meth:`advance` takes the scratch from :meth:`start_chain` (set per class from its signature).
    _advance_takes_scratch: bool = False

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        init = cls.__dict__.get("__init__")
        if init is not None and not getattr(init, "_validates_after", False):
            cls.__init__ = _validating(init)
        cls._advance_takes_scratch = _takes_scratch(cls.advance)

    def __init__(self) -> None:
        """No parameters; subclasses store theirs (scikit-learn style) and are validated after."""

    #: Whether the newest observation takes part in the match (``d``) or the
    #: paper's literal indices are read (``d'(i, t) = d(i-1, t-1)``).  Every
    #: built-in metric takes it as a constructor argument; a subclass that
    #: does not gets this default.
    include_current: bool = True

    #: The class of the bound state :meth:`bind` returns.
    state_type: type = None  # HistoryState, set below

    # ------------------------------------------------------------ contract
    def validate(self) -> None:
        """Raise ConfigError naming the first invalid parameter; return None if all are valid.

        Called right after ``__init__`` (so every metric is valid once
        built) and again by agents at construction.  Override it to check
        your own parameters and call ``super().validate()``.
        """
        _check_flag(self, "include_current")

    def start_chain(self, chain):
        """The per-chain scratch :meth:`advance` needs on ``chain`` (an index, buffers), or None; default None.

        Called once per bound state, before the first :meth:`advance`.
        Return any object (for checkpoints: plain data or a class decorated
        with :func:`ibrl.core.state_io.state_class`); it comes back as
        ``advance``'s fifth argument.  Check the parameters against the
        chain here (raise ConfigError naming the parameter).  ``chain.start``
        may be > 0 (a window of an evicting chain); the first ``advance`` is
        then at ``t = chain.start``.
        """
        return None

    @abc.abstractmethod
    def advance(self, chain, t: int, prev_ids: np.ndarray, prev_scores: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One step of the recurrence: ``d_t`` from ``d_{t-1}``.

        Parameters
        ----------
        chain:
            The chain; instance ``t`` is held and so are the candidates
            ``chain.start .. t - 1``.  Newer instances may be held too (a
            state bound to a chain that already held instances replays
            them): never read past ``t``.  Read only.
        t:
            Time id of the instance being added, ``chain.start <= t <= chain.newest``.
            Ids increase by 1 from one call to the next.
        prev_ids, prev_scores:
            What the previous call returned (``d_{t-1}``; empty arrays on
            the first call for a chain).  Ids below ``chain.start`` may be
            among them (they were evicted since): skip them.
        scratch:
            (Only if the signature names a fifth argument.)  What
            :meth:`start_chain` returned for this bound state; update it in place.

        Returns
        -------
        ids : np.ndarray
            int64, strictly ascending time ids in ``chain.start .. t - 1``:
            the candidates with a score (zeros allowed; ids left out score 0).
        scores : np.ndarray
            float64, same shape, finite and >= 0: ``d(i, t)`` for each id,
            with no carry when ``i`` or ``t`` opens an episode
            (``chain.is_episode_start``).

        The bound state keeps the returned arrays as ``d_t`` and hands them
        back as ``prev_ids``/``prev_scores`` on the next call; do not modify
        them afterwards.
        """

    @abc.abstractmethod
    def reference_score(self, chain, i: int, t: int) -> float:
        """``d(i, t)`` by the recursion as written, walking both histories back (slow, stateless).

        ``chain.start <= i < t <= chain.newest``; never walk below
        ``chain.start`` (a window of an evicting chain is the whole
        history).  Write it as plainly as the definition: it is what
        :meth:`advance` is proved equal to.
        """

    def scores_are_positive(self) -> bool:
        """Speed hint: True if every score :meth:`advance` returns is > 0 (skips a zero filter).

        Default False (always correct).  Return True only if it holds for
        these parameters.
        """
        return False

    def bind(self, chain) -> "HistoryState":
        """This metric's running state on ``chain``, kept current by the chain from now on (see :class:`HistoryState`).

        Replays the instances ``chain`` holds (O(chain)), then registers
        with the chain, which pushes every later append into it.  Raises
        ConfigError (from :meth:`start_chain`) if the parameters do not fit
        the chain.
        """
        return self.state_type(self, chain)

    def bound_to(self, chain, attach: bool = True) -> "HistoryState":
        """This metric's state bound to ``chain``: the one :meth:`bind` made (an agent's), else a one-off state.

        A one-off state runs on a private copy of this metric as it is at
        the first read (the spec is never written) and stays registered with the chain only while this
        metric object lives, so reading the same metric after every append
        is incremental, while a throw-away metric (``make_metric("nsm").scores(chain)``)
        leaves no state behind for the chain to push.  It is transient:
        not saved or copied with the chain.  ``attach=False``: a throw-away
        state, never registered.
        """
        for state in chain.bound_states:
            if state.metric is self or state.owner is not None and state.owner() is self:
                return state
        state = self.state_type(copy.copy(self), chain, attach=attach)
        if attach:
            state.owner = weakref.ref(self, state._release)
        return state

    # ------------------------------------------------------------ queries
    #: Instances of the rollout's episode a :class:`HistoryQuery` keeps (None: all; the fallback needs them).
    query_keeps: int | None = None

    def uses_rewards(self) -> bool:
        """Whether the scores read rewards (a rollout must then be given them).  Default True (the safe answer)."""
        return True

    def start_query(self, chain) -> HistoryQuery:
        """A fresh :class:`HistoryQuery` against ``chain`` as it is now (see :meth:`HistoryState.start_query`)."""
        return self.bound_to(chain).start_query()

    def query(self, chain, query: HistoryQuery, action: int, features: np.ndarray,
              reward: float) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`HistoryState.query` on this metric's state bound to ``chain`` (see :meth:`bound_to`)."""
        return self.bound_to(chain).query(query, action, features, reward)

    def query_advance(self, chain, query: HistoryQuery, prev_ids: np.ndarray,
                      prev_scores: np.ndarray, scratch=None) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`advance` for a query: ``d_{q,t}`` over the chain's held time ids from ``d_{q,t-1}``, read only.

        ``query.newest`` is the query instance, ``query.t`` its time id in
        the twin chain; ``scratch`` is the bound state's, current with the
        chain (passed only to a metric whose ``advance`` takes it; read it,
        never write it).  Returns ``(ids, scores)`` as :meth:`advance` does
        (ids ascending in ``chain.start .. chain.end - 1``).  The built-in
        metrics override it with their fast recurrence; this default builds
        the twin chain and calls :meth:`reference_score` for every
        candidate (correct for any metric, O(chain x match length) a call).
        """
        twin = twin_chain(chain, query.episode)
        ids = chain.time_ids()
        return ids, np.array([self.reference_score(twin, int(i), twin.newest) for i in ids], dtype=np.float64)

    # ------------------------------------------------------------ one-off reads
    def sparse_scores(self, chain) -> tuple[np.ndarray, np.ndarray]:
        """``(positions, scores)``: the non-zero entries of :meth:`scores`, positions ascending (int64, float64).

        From this metric's state bound to ``chain`` (bound now if it has none, see :meth:`bound_to`).
        """
        return self.bound_to(chain).sparse_scores()

    def scores(self, chain) -> np.ndarray:
        """Dense float64 vector of length ``len(chain) - 1``: entry ``j`` is ``d(chain.start + j, newest)``.

        From this metric's state bound to ``chain`` (bound now if it has
        none, see :meth:`bound_to`).  Raises :class:`ConfigError` (from
        :meth:`start_chain`) if the parameters do not fit the chain.
        """
        return self.bound_to(chain).scores()

    # ------------------------------------------------------------- reference
    def reference_scores(self, chain) -> np.ndarray:
        """The same vector as :meth:`scores`, from :meth:`reference_score` (slow; keeps no state)."""
        t = chain.newest
        out = np.zeros(max(len(chain) - 1, 0), dtype=np.float64)
        for j, i in enumerate(range(chain.start, t)):
            if self.include_current:
                out[j] = self.reference_score(chain, i, t)
            elif not (chain.is_episode_start(i) or chain.is_episode_start(t)) and i - 1 >= chain.start:
                out[j] = self.reference_score(chain, i - 1, t - 1)
        return out

    # ------------------------------------------------------------- files written before bound states
    @staticmethod
    def scratch_from_legacy(legacy: dict):
        """The scratch :meth:`start_chain` would have built, from the private attributes of a metric saved before bound states; None: replay the chain instead."""
        return None

    def pop_legacy_state(self) -> dict:
        """The running state a metric saved before bound states carried in its private attributes, removed from it.

        For an agent loading such a file: it turns them into its bound
        state (:meth:`HistoryState.from_legacy`), and the spec keeps only
        its parameters.  Empty for a metric saved since.
        """
        return pop_private(self)


HistoryMetric.__init__ = _validating(HistoryMetric.__init__)


@state_class
class HistoryState:
    """A history metric bound to one chain: ``d_t`` and ``d_{t-1}`` of the newest instance, pushed on each append.

    Made by :meth:`HistoryMetric.bind`.  The chain calls :meth:`push` right
    after every append (:attr:`ibrl.core.InstanceChain.bound_states`), so the
    state always describes the chain's newest instance.  Attributes:
    ``metric`` (the spec), ``chain``, ``t`` (the newest time id taken in),
    ``cur_ids``/``cur_vals`` (``d_t``), ``prev_ids``/``prev_vals``
    (``d_{t-1}``) and ``scratch`` (what the metric's ``start_chain`` returned).
    """

    #: For a one-off state (:meth:`HistoryMetric.bound_to`): a weak reference to the metric it serves, which
    #: runs on a private copy (``metric``); the state unbinds itself when that metric is gone.  None: bound by ``bind``.
    owner = None

    @property
    def transient(self) -> bool:
        """Whether the chain leaves this state out when it is saved or copied (a one-off state: a cache)."""
        return self.owner is not None

    def _release(self, _ref) -> None:
        self.unbind()

    def __init__(self, metric: HistoryMetric, chain, attach: bool = True):
        self.metric = metric
        self.chain = chain
        self.t = chain.start - 1
        self.cur_ids, self.cur_vals = _EMPTY_IDS, _EMPTY_VALS
        self.prev_ids, self.prev_vals = _EMPTY_IDS, _EMPTY_VALS
        self.scratch = metric.start_chain(chain)
        self._resolve()
        self._replay()
        if attach:
            chain.bound_states.append(self)

    def _resolve(self) -> None:
        """The step's callables, derived from the metric (never saved)."""
        metric = self.metric
        self._extra = (self.scratch,) if metric._advance_takes_scratch else ()
        self._advance = metric.advance
        self._positive = metric.scores_are_positive()

    def _replay(self) -> None:
        for _ in range(self.t + 1, self.chain.end):
            self.push()

    def __getstate__(self) -> dict:
        return {name: value for name, value in self.__dict__.items()
                if name not in ("_extra", "_advance", "_positive", "owner")}

    def __setstate__(self, state: dict) -> None:
        worker = state.pop("worker", None)
        self.__dict__.update(state)
        if worker is not None and worker is not self.metric:  # saved while a metric kept its state on a private copy
            self.scratch = self.metric.scratch_from_legacy(vars(worker))
        self._resolve()

    def push(self) -> None:
        """Take in the chain's next instance (time id ``t + 1``); the chain calls it after each append."""
        u = self.t + 1
        self.prev_ids, self.prev_vals = prev_ids, prev_vals = self.cur_ids, self.cur_vals
        self.cur_ids, self.cur_vals = self._advance(self.chain, u, prev_ids, prev_vals, *self._extra)
        self.t = u

    def sparse_scores(self) -> tuple[np.ndarray, np.ndarray]:
        """``(positions, scores)`` of the newest instance: the non-zero entries of :meth:`scores`, positions ascending."""
        chain = self.chain
        if chain.end == chain.start:
            return _EMPTY_IDS, _EMPTY_VALS
        if self.metric.include_current:
            return self._positions(self.cur_ids, self.cur_vals)
        return self._positions(*self._shifted())

    def _positions(self, ids: np.ndarray, vals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(positions, scores)`` from time ids and scores: zeros dropped (unless the metric says there are none)."""
        if not self._positive:
            nz = vals > 0
            if not nz.all():
                ids, vals = ids[nz], vals[nz]
        start = self.chain.start
        return (ids - start if start else ids), vals

    def _shifted(self) -> tuple[np.ndarray, np.ndarray]:
        """``d'(i, t) = d_{t-1}(i-1)``, zero where ``i`` or ``t`` opens an episode."""
        chain = self.chain
        if chain.actions_buf[chain.slot_of(chain.newest)] == -1 or len(self.prev_ids) == 0:
            return _EMPTY_IDS, _EMPTY_VALS
        ids = self.prev_ids + 1
        keep = (ids >= chain.start) & (chain.actions_buf[chain.slot_of(ids)] != -1)
        return ids[keep], self.prev_vals[keep]

    def scores(self) -> np.ndarray:
        """Dense float64 vector of length ``len(chain) - 1``: entry ``j`` is ``d(chain.start + j, newest)``."""
        out = np.zeros(max(len(self.chain) - 1, 0), dtype=np.float64)
        pos, vals = self.sparse_scores()
        out[pos] = vals
        return out

    def nbytes(self) -> int:
        """Bytes of numpy state the metric keeps for this chain: its scratch's ``nbytes()``, else 0."""
        return self.scratch.nbytes() if isinstance(self.scratch, MemoryAccounting) else 0

    def unbind(self) -> None:
        """Stop taking in the chain's appends (the state then describes the chain as it was)."""
        self.chain.bound_states[:] = [s for s in self.chain.bound_states if s is not self]

    # ------------------------------------------------------------ queries
    def start_query(self) -> HistoryQuery:
        """A fresh :class:`HistoryQuery` against the chain as it is now (its memory frozen for the query)."""
        return HistoryQuery(self.chain, self.metric.query_keeps)

    def query(self, query: HistoryQuery, action: int, features: np.ndarray, reward: float) -> tuple[np.ndarray, np.ndarray]:
        """The scores of a rollout's new instance against the frozen chain: ``(positions, scores)`` as :meth:`sparse_scores`.

        ``(action, features, reward)`` is the rollout's newest instance
        (action -1 opens an episode, and its reward counts as 0, as the
        chain stores it; ``features`` as the chain stores them).
        Its candidates are every instance the chain held when ``query`` was
        made (positions ``0 .. len(chain) - 1``, the newest included); the
        rollout's own instances never are.  The scores are, by definition,
        what :meth:`HistoryMetric.reference_scores` gives for the newest
        instance of :func:`~ibrl.core.chain.twin_chain` ``(chain, episode so
        far)``, restricted to the chain's time ids.  Nothing of the state or
        the chain changes: the rollout's side of the recurrence lives in ``query``.

        Raises
        ------
        MetricStateError
            If the chain changed since ``query`` was made, or the query's
            first instance does not open an episode.
        """
        chain, metric = self.chain, self.metric
        if query.uid != chain.uid or query.end != chain.end:
            raise MetricStateError(f"{type(metric).__name__}.query: the chain changed since the query was started "
                                   "(start a new one)")
        query.push(action, features, 0.0 if action == -1 else reward)  # an episode opens with reward 0, as stored
        extra = (self._query_scratch(),) if metric._advance_takes_scratch else ()
        query.cur_ids, query.cur_vals = metric.query_advance(chain, query, query.prev_ids, query.prev_vals, *extra)
        if metric.include_current:
            ids, vals = query.cur_ids, query.cur_vals
        elif action == -1 or query.prev_ids.shape[0] == 0:  # d'(i, t) = d(i-1, t-1): nothing when t opens
            ids, vals = _EMPTY_IDS, _EMPTY_VALS
        else:
            ids, vals = query.prev_ids + 1, query.prev_vals
            inside = ids < chain.end
            ids, vals = ids[inside], vals[inside]
            keep = chain.actions_buf[chain.slot_of(ids)] != -1
            ids, vals = ids[keep], vals[keep]
        return self._positions(ids, vals)

    def _query_scratch(self):
        """The scratch a query reads (the step path's; a subclass may keep another when the step path has none)."""
        return self.scratch

    # ------------------------------------------------------------ files written before bound states
    @classmethod
    def from_legacy(cls, metric: HistoryMetric, chain, legacy: dict) -> "HistoryState":
        """The bound state of an agent saved before bound states, from its metric's private attributes ``legacy``.

        Registered with ``chain``.  The running state is taken over where it
        describes the chain's newest instance (exact, also for an evicting
        chain); otherwise the state is rebuilt by replaying the chain
        (deterministic, and exact for a chain that never evicted).
        """
        state = cls.__new__(cls)
        state.metric, state.chain, state.t, state.scratch = metric, chain, chain.newest, None
        state.cur_ids, state.cur_vals = state.prev_ids, state.prev_vals = _EMPTY_IDS, _EMPTY_VALS
        if not state._take_legacy(legacy):
            return metric.bind(chain)
        state._resolve()
        chain.bound_states.append(state)
        return state

    def _legacy_dense_current(self, legacy: dict) -> bool:
        """Whether a legacy metric's dense state describes the chain's newest instance; if so, takes ``d_t`` and ``d_{t-1}``."""
        if legacy.get("_uid") != self.chain.uid or legacy.get("_t") != self.chain.newest:
            return False
        self.cur_ids, self.cur_vals = legacy.get("_cur_ids", _EMPTY_IDS), legacy.get("_cur_vals", _EMPTY_VALS)
        self.prev_ids, self.prev_vals = legacy.get("_prev_ids", _EMPTY_IDS), legacy.get("_prev_vals", _EMPTY_VALS)
        return True

    def _take_legacy(self, legacy: dict) -> bool:
        """Take over a legacy metric's running state; False if it does not describe the chain as it is."""
        if not self._legacy_dense_current(legacy):
            return False
        metric = self.metric
        if metric._advance_takes_scratch:
            self.scratch = metric.scratch_from_legacy(legacy)
            return self.scratch is not None
        return True


HistoryMetric.state_type = HistoryState
