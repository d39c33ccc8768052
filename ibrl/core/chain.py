"""The instance chain: an agent's whole experience, column-wise in numpy.

Instance ``s_t = (a_t, o_t, r_t)``: ``a_t`` is the action that *led into*
the instance, ``o_t`` (encoded features) and ``r_t`` what was perceived
after it.  The first instance of an episode has action ``-1`` and reward 0.

Every instance gets a *time id*: 0 for the first one ever stored, then
consecutive.  With a ``capacity``, storage is a ring buffer and the oldest
instances are evicted; time ids never change, so whatever a metric
remembers about an id stays valid.  The instances held are the ids
``start .. end - 1``; ``len(chain) == end - start``.

Physical storage is exposed for the hot paths (metrics, selectors, update
rules): the buffers ``actions_buf``, ``features_buf``, ``rewards_buf``,
``episodes_buf``, ``terminal_buf`` and ``q_buf`` are indexed by *slot*,
``slot_of(time_id)``.  Only ``q_buf`` may be written by outside code.

The chain's whole state is a plain dict, :meth:`InstanceChain.to_state` /
:meth:`InstanceChain.from_state` (numpy columns of the held instances plus
JSON-able scalars); turning it into bytes, with a version and a checksum,
is :mod:`ibrl.core.persistence`'s business, which imports this module (and
not the other way round).
"""

from __future__ import annotations

import itertools
import math
import operator
from typing import Any, Mapping, NamedTuple, Sequence

import numpy as np

from ibrl.core.errors import ChainFormatError, ConfigError, InvalidInstanceError

_chain_uids = itertools.count(1)

#: The per-instance columns: state key (and reader method) -> slot-indexed buffer.
#: The one list of the chain's storage; growth, ``nbytes`` and the state all read it.
COLUMNS = {
    "actions": "actions_buf",
    "features": "features_buf",
    "rewards": "rewards_buf",
    "episodes": "episodes_buf",
    "terminals": "terminal_buf",
    "q": "q_buf",
}

#: The scalar fields of :meth:`InstanceChain.to_state`: the constructor's arguments, then the counters.
_SETTINGS = ("n_features", "n_actions", "capacity", "feature_dtype", "initial_q", "global_features", "feature_levels")
_COUNTERS = ("start", "end", "n_episodes")


def check_action(action, n_actions: int, what: str = "action") -> int:
    """``action`` as an int in ``0 .. n_actions - 1``, or InvalidInstanceError naming ``what``."""
    if type(action) is int and 0 <= action < n_actions:
        return action  # the usual case (an agent's step), without the conversions below
    try:
        a = int(action)
    except (TypeError, ValueError, OverflowError):
        raise InvalidInstanceError(f"{what} must be an integer, got {action!r}") from None
    if a != action or not 0 <= a < n_actions:
        raise InvalidInstanceError(f"{what} {action!r} is outside 0..{n_actions - 1}")
    return a


def check_reward(reward, what: str = "reward") -> float:
    """``reward`` as a finite float, or InvalidInstanceError naming ``what``."""
    if type(reward) is float and math.isfinite(reward):
        return reward  # the usual case, without the conversion below
    try:
        r = float(reward)
    except (TypeError, ValueError, OverflowError):
        raise InvalidInstanceError(f"{what} must be a number, got {reward!r}") from None
    if not math.isfinite(r):
        raise InvalidInstanceError(f"{what} must be finite, got {reward!r}")
    return r


class Instance(NamedTuple):
    """One stored instance, as returned by :meth:`InstanceChain.get`."""

    time_id: int
    action: int
    features: np.ndarray
    reward: float
    episode: int
    terminal: bool
    q: np.ndarray


class InstanceChain:
    """Time-ordered memory of instances with per-instance action values ``Q[i, a]``.

    Parameters
    ----------
    n_features:
        Length of every encoded observation.
    n_actions:
        Number of discrete actions; ``Q`` has this many columns.
    capacity:
        Maximum number of instances held (``None``: unbounded).  Past it
        the oldest instance is evicted on each append (FIFO).
    feature_dtype:
        dtype of the feature column (the encoder's ``dtype``: a small
        integer type for discrete observations, float64 for continuous).
    initial_q:
        Value every new instance's ``Q`` row starts with until an agent
        writes its estimate.
    global_features:
        Indices of the features the environment marked as global (coarse
        position, compass heading), or ``None``.  Metrics that split
        features (WNNM) default to these.
    feature_levels:
        For integer features, the number of codes of each (codes are
        ``0 .. levels - 1``), or ``None``.  Lets metrics pack features into
        bit sets.

    Raises
    ------
    ConfigError
        If ``n_features`` or ``n_actions`` < 1, ``capacity`` < 2,
        ``initial_q`` is not finite, or ``global_features`` /
        ``feature_levels`` do not fit ``n_features``.
    """

    def __init__(
        self,
        n_features: int,
        n_actions: int,
        capacity: int | None = None,
        feature_dtype: np.dtype | type | str = np.float64,
        initial_q: float = 0.0,
        global_features: Sequence[int] | None = None,
        feature_levels: Sequence[int] | None = None,
    ):
        if int(n_features) < 1:
            raise ConfigError(f"InstanceChain: n_features must be >= 1, got {n_features}")
        if int(n_actions) < 1:
            raise ConfigError(f"InstanceChain: n_actions must be >= 1, got {n_actions}")
        if capacity is not None and int(capacity) < 2:
            raise ConfigError(f"InstanceChain: capacity must be >= 2 or None, got {capacity}")
        if not math.isfinite(float(initial_q)):
            raise ConfigError(f"InstanceChain: initial_q must be finite, got {initial_q}")
        self.n_features = int(n_features)
        self.n_actions = int(n_actions)
        self.capacity = None if capacity is None else int(capacity)
        self.feature_dtype = np.dtype(feature_dtype)
        self.initial_q = float(initial_q)
        self.global_features = None if global_features is None else tuple(int(i) for i in global_features)
        if self.global_features is not None:
            bad = [i for i in self.global_features if not 0 <= i < self.n_features]
            if bad:
                raise ConfigError(f"InstanceChain: global_features {bad} outside 0..{self.n_features - 1}")
        self.feature_levels = None if feature_levels is None else tuple(int(v) for v in feature_levels)
        if self.feature_levels is not None and len(self.feature_levels) != self.n_features:
            raise ConfigError(f"InstanceChain: feature_levels has {len(self.feature_levels)} entries, expected {self.n_features}")
        self.uid = next(_chain_uids)
        self.start = 0
        self.end = 0
        self.n_episodes = 0
        self._allocate(self._slots_for(0))
        #: States bound to this chain (a metric's :meth:`~ibrl.metrics.HistoryMetric.bind`): each one's
        #: ``push()`` is called right after every append, so they never fall behind.  Saved and copied with the
        #: chain, except those whose ``transient`` attribute is true (caches of one-off reads).
        self.bound_states: list = []

    def _allocate(self, size: int) -> None:
        """Fresh zeroed buffers of ``size`` slots for every column."""
        for name, (shape, dtype) in self._column_layout().items():
            setattr(self, COLUMNS[name], np.zeros((size,) + shape, dtype=dtype))

    def _column_layout(self) -> dict[str, tuple[tuple[int, ...], np.dtype]]:
        """Per column: the shape of one instance's entry and the dtype."""
        action_dtype = np.int8 if self.n_actions < 127 else np.int16 if self.n_actions < 32767 else np.int32
        return {
            "actions": ((), np.dtype(action_dtype)),
            "features": ((self.n_features,), self.feature_dtype),
            "rewards": ((), np.dtype(np.float64)),
            "episodes": ((), np.dtype(np.int32)),
            "terminals": ((), np.dtype(np.bool_)),
            "q": ((self.n_actions,), np.dtype(np.float64)),
        }

    def _slots_for(self, end: int) -> int:
        """The growth rule: slots allocated once time ids ``0 .. end - 1`` were stored.

        64 to begin with, doubled as needed, never more than ``capacity``.
        """
        size = 64 if self.capacity is None else min(64, self.capacity)
        while size < end and (self.capacity is None or size < self.capacity):
            size = size * 2 if self.capacity is None else min(size * 2, self.capacity)
        return size

    # ------------------------------------------------------------------ size
    def __getstate__(self) -> dict[str, Any]:
        # Slots are written in order, so past min(end, physical_size) the buffers are zeros: a state
        # file (and a deepcopy) keeps the written slots only, and the same layout comes back.
        state = dict(self.__dict__)
        # a transient bound state (a one-off read's cache) is rebuilt when asked for again, never saved
        state["bound_states"] = [s for s in self.bound_states if not getattr(s, "transient", False)]
        used = min(self.end, self.physical_size)
        state["_physical_size"] = self.physical_size
        for name in COLUMNS.values():
            state[name] = state[name][:used]
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        state = dict(state)
        state.setdefault("bound_states", [])  # a chain saved before bound states
        size = int(state.pop("_physical_size"))
        for name in COLUMNS.values():
            written = state[name]
            full = np.zeros((size,) + written.shape[1:], dtype=written.dtype)
            full[: written.shape[0]] = written
            state[name] = full
        self.__dict__.update(state)

    def __len__(self) -> int:
        return self.end - self.start

    @property
    def newest(self) -> int:
        """Time id of the newest instance (``end - 1``); -1 when empty."""
        return self.end - 1

    @property
    def physical_size(self) -> int:
        """Number of slots allocated (grows by doubling up to ``capacity``)."""
        return self.actions_buf.shape[0]

    def slot_of(self, time_id):
        """Buffer slot(s) of time id(s) (int or int64 array); does not check that they are held."""
        if self.capacity is None:
            return time_id
        return time_id % self.capacity

    def held(self, time_id: int) -> bool:
        """Whether ``time_id`` is currently stored."""
        return self.start <= time_id < self.end

    # ---------------------------------------------------------------- writes
    def begin_episode(self, obs) -> int:
        """Store the first instance of a new episode (action -1, reward 0); returns its time id.

        ``obs`` is the encoded observation, shape ``(n_features,)``; integer
        codes are cast to ``feature_dtype`` if they fit.  Raises
        :class:`InvalidInstanceError` (nothing stored) if it does not fit.
        """
        features = self._check_features(obs)
        self.n_episodes += 1
        return self._store(-1, features, 0.0, False)

    def append(self, action: int, obs, reward: float, terminal: bool = False) -> int:
        """Store the instance reached by ``action``; returns its time id.

        ``obs``: shape ``(n_features,)`` (see :meth:`begin_episode`);
        ``reward``: a finite float; ``terminal=True`` closes the episode (no
        bootstrap past it; the next instance must open a new episode).
        With a capacity, the oldest instance is evicted first.

        Raises :class:`InvalidInstanceError` (a ValueError) before writing
        anything if no episode was begun, the action is out of range, the
        observation has the wrong shape or is not finite, or the reward is
        NaN or infinite.
        """
        if self.end == 0 or self.terminal_buf[self.slot_of(self.end - 1)]:
            raise InvalidInstanceError("InstanceChain.append: call begin_episode(obs) first (no episode is open)")
        a = check_action(action, self.n_actions, "InstanceChain.append: action")
        r = check_reward(reward, "InstanceChain.append: reward")
        features = self._check_features(obs)
        return self._store(a, features, r, bool(terminal))

    def _append_validated(self, action: int, features: np.ndarray, reward: float, terminal: bool) -> int:
        """``append`` for callers that already validated everything (an agent with its Encoder,
        ``check_action`` and ``check_reward``): skips the second round of checks on the hot path."""
        if self.end == 0 or self.terminal_buf[self.slot_of(self.end - 1)]:
            raise InvalidInstanceError("InstanceChain.append: call begin_episode(obs) first (no episode is open)")
        return self._store(action, features, reward, terminal)

    def _check_features(self, obs) -> np.ndarray:
        if type(obs) is np.ndarray:
            arr = obs
        else:
            try:
                arr = np.asarray(obs)
            except (ValueError, TypeError) as exc:  # ragged or unreadable
                raise InvalidInstanceError(f"InstanceChain: observation {obs!r} is not a flat numeric vector: {exc}") from None
        if arr.dtype == self.feature_dtype and arr.shape == (self.n_features,) and self.feature_levels is None and arr.dtype.kind in "iu":
            return arr  # integer codes of the right type and no levels to check
        if arr.shape != (self.n_features,):
            raise InvalidInstanceError(f"InstanceChain: observation must have shape ({self.n_features},), got {arr.shape}")
        if arr.dtype.kind not in "biuf":
            raise InvalidInstanceError(f"InstanceChain: observation must be numeric, got dtype {arr.dtype}")
        if arr.dtype.kind == "f" and not np.isfinite(arr).all():
            raise InvalidInstanceError(f"InstanceChain: observation contains NaN or infinity: {arr}")
        if self.feature_levels is not None and arr.dtype.kind in "iu":
            codes = arr.tolist()
            if min(codes) < 0 or not all(map(operator.lt, codes, self.feature_levels)):
                raise InvalidInstanceError(f"InstanceChain: observation codes {codes} outside the feature levels {self.feature_levels}")
        if self.feature_dtype.kind in "iu" and arr.dtype != self.feature_dtype:
            cast = arr.astype(self.feature_dtype)
            if not np.array_equal(cast, arr):
                raise InvalidInstanceError(
                    f"InstanceChain: observation {arr} does not fit the feature dtype {self.feature_dtype}"
                )
            return cast
        return arr

    def _store(self, action: int, features: np.ndarray, reward: float, terminal: bool) -> int:
        t = self.end
        if self.capacity is None or t < self.capacity:
            if t >= self.physical_size:
                self._grow()
        elif t - self.start >= self.capacity:
            self.start += 1  # evict the oldest: its slot is the one t reuses
        s = self.slot_of(t)
        self.actions_buf[s] = action
        self.features_buf[s] = features
        self.rewards_buf[s] = reward
        self.episodes_buf[s] = self.n_episodes - 1
        self.terminal_buf[s] = terminal
        self.q_buf[s] = self.initial_q
        self.end = t + 1
        for state in self.bound_states:
            state.push()
        return t

    def mark_terminal(self) -> None:
        """Mark the newest instance as the end of its episode (no bootstrap past it)."""
        if self.end == 0:
            raise InvalidInstanceError("InstanceChain.mark_terminal: the chain is empty")
        self.terminal_buf[self.slot_of(self.end - 1)] = True

    def _grow(self) -> None:
        new = self._slots_for(self.physical_size + 1)
        for name in COLUMNS.values():
            old = getattr(self, name)
            grown = np.zeros((new,) + old.shape[1:], dtype=old.dtype)
            grown[: old.shape[0]] = old
            setattr(self, name, grown)

    # ----------------------------------------------------------------- reads
    def time_ids(self) -> np.ndarray:
        """Time ids held, oldest first (int64)."""
        return np.arange(self.start, self.end, dtype=np.int64)

    def _ordered(self, buf: np.ndarray) -> np.ndarray:
        if self.capacity is None or self.end <= self.capacity:
            return buf[self.start : self.end].copy()
        return buf[self.slot_of(self.time_ids())]

    def actions(self) -> np.ndarray:
        """Actions of the held instances, oldest first (-1 opens an episode); a copy, int8 (wider for many actions)."""
        return self._ordered(self.actions_buf)

    def features(self) -> np.ndarray:
        """Features of the held instances, shape (len, n_features), ``feature_dtype``, oldest first; a copy."""
        return self._ordered(self.features_buf)

    def rewards(self) -> np.ndarray:
        """Rewards of the held instances, oldest first; a float64 copy."""
        return self._ordered(self.rewards_buf)

    def episodes(self) -> np.ndarray:
        """Episode index (0-based, counted since the chain was made) of each held instance; an int32 copy."""
        return self._ordered(self.episodes_buf)

    def terminals(self) -> np.ndarray:
        """Whether each held instance ended its episode by termination; a bool copy."""
        return self._ordered(self.terminal_buf)

    def q(self) -> np.ndarray:
        """Action values of the held instances, shape (len, n_actions), oldest first (a copy)."""
        return self._ordered(self.q_buf)

    def next_actions(self, ids: np.ndarray) -> np.ndarray:
        """The action that followed each held time id in ``ids``: -1 after an episode's last instance and after the newest.

        (An instance that closed its episode is followed by the next
        episode's first instance, action -1; the newest has no successor
        yet, which matters when a rollout queries this chain as a frozen memory.)
        """
        after = ids + 1
        newest = after >= self.end
        if not newest.any():
            return self.actions_buf[self.slot_of(after)]
        # the newest's successor slot may lie past a full buffer (or hold the oldest instance of a ring)
        following = np.full(ids.shape, -1, dtype=self.actions_buf.dtype)
        following[~newest] = self.actions_buf[self.slot_of(after[~newest])]
        return following

    def is_episode_start(self, time_id: int) -> bool:
        """Whether ``time_id`` opens an episode (its action is -1)."""
        return bool(self.actions_buf[self.slot_of(time_id)] == -1)

    def get(self, time_id: int) -> Instance:
        """The instance with this time id; raises IndexError if it is not held."""
        if not self.held(time_id):
            raise IndexError(f"time id {time_id} is not held (held: {self.start}..{self.end - 1})")
        s = self.slot_of(time_id)
        return Instance(
            time_id,
            int(self.actions_buf[s]),
            self.features_buf[s].copy(),
            float(self.rewards_buf[s]),
            int(self.episodes_buf[s]),
            bool(self.terminal_buf[s]),
            self.q_buf[s].copy(),
        )

    def nbytes(self) -> int:
        """Bytes of numpy storage allocated (all slots, including growth slack)."""
        return sum(getattr(self, name).nbytes for name in COLUMNS.values())

    def __repr__(self) -> str:
        cap = "" if self.capacity is None else f", capacity={self.capacity}"
        return (
            f"InstanceChain(n_features={self.n_features}, n_actions={self.n_actions}{cap}; "
            f"held {len(self)} instances, ids {self.start}..{self.end - 1}, {self.n_episodes} episodes)"
        )

    # ----------------------------------------------------------------- state
    def to_state(self) -> dict[str, Any]:
        """The chain as a plain dict: what :meth:`from_state` rebuilds it from.

        Scalars (JSON-able): the constructor's arguments ``n_features``,
        ``n_actions``, ``capacity``, ``feature_dtype`` (a numpy dtype
        string), ``initial_q``, ``global_features``, ``feature_levels``
        (lists or None), and the counters ``start``, ``end``,
        ``n_episodes``.  Arrays (copies, held instances oldest first, as the
        reader methods return them): ``actions``, ``features``, ``rewards``,
        ``episodes``, ``terminals``, ``q``.  Time ids are kept; the
        physical layout (slots, growth slack) is not part of the state.
        """
        state: dict[str, Any] = {
            "n_features": self.n_features,
            "n_actions": self.n_actions,
            "capacity": self.capacity,
            "feature_dtype": self.feature_dtype.str,
            "initial_q": self.initial_q,
            "global_features": None if self.global_features is None else list(self.global_features),
            "feature_levels": None if self.feature_levels is None else list(self.feature_levels),
            "start": self.start,
            "end": self.end,
            "n_episodes": self.n_episodes,
        }
        for name in COLUMNS:
            state[name] = getattr(self, name)()
        return state

    @classmethod
    def from_state(cls, state: Mapping[str, Any]) -> "InstanceChain":
        """The chain :meth:`to_state` described, with the same time ids (a new ``uid``).

        Everything is checked before the chain is built: every field is
        present, the settings are valid constructor arguments, the counters
        fit the growth and eviction rules (``start == max(0, end -
        capacity)``), every column has ``end - start`` rows, the chain's
        dtype kind and trailing shape, and values a chain could have written
        (actions in ``-1 .. n_actions - 1``, finite rewards and Q, episode
        indices that count the episode starts, a terminal instance followed
        only by an episode start).

        Raises
        ------
        ChainFormatError
            Naming the first field that is missing or wrong.
        """
        missing = [k for k in _SETTINGS + _COUNTERS + tuple(COLUMNS) if k not in state]
        if missing:
            raise ChainFormatError(f"chain state: missing field(s) {missing}")
        try:
            chain = cls(**{k: state[k] for k in _SETTINGS})
        except (ConfigError, TypeError, ValueError) as exc:
            raise ChainFormatError(f"chain state: invalid settings: {exc}") from None
        start, end, n_episodes = (_state_int(state, k) for k in _COUNTERS)
        expected_start = 0 if chain.capacity is None else max(0, end - chain.capacity)
        if not 0 <= start <= end or start != expected_start:
            raise ChainFormatError(
                f"chain state: start = {start} with end = {end} and capacity {chain.capacity} "
                f"(a chain holding ids start..end-1 has start = {expected_start})"
            )
        n = end - start
        columns = {name: _state_column(state, name, n, shape, dtype) for name, (shape, dtype) in chain._column_layout().items()}
        _check_consistency(columns, start, n_episodes, chain.n_actions)
        chain._allocate(chain._slots_for(end))
        chain.start, chain.end, chain.n_episodes = start, end, n_episodes
        slots = chain.slot_of(chain.time_ids())
        for name, buf in COLUMNS.items():
            getattr(chain, buf)[slots] = columns[name]
        return chain


def twin_chain(chain: InstanceChain, episode) -> InstanceChain:
    """The frozen ``chain`` (its held instances, same time ids) with ``episode`` appended after it, unbounded.

    ``episode``: ``(action, features, reward)`` tuples, the first with
    action -1.  The twin's candidates below ``chain.end`` are the frozen
    chain's; its ``start`` is the chain's, so a walk back stops where the
    frozen memory does.  What a query is defined by (see
    :meth:`ibrl.metrics.HistoryMetric.query`); O(chain) to build, for references and
    for the fallback of :meth:`ibrl.metrics.HistoryMetric.query_advance`.
    """
    twin = InstanceChain(chain.n_features, chain.n_actions, None, chain.feature_dtype, chain.initial_q,
                         chain.global_features, chain.feature_levels)
    twin._allocate(twin._slots_for(chain.end + len(episode)))
    held = chain.time_ids()
    for name in COLUMNS.values():
        getattr(twin, name)[held] = getattr(chain, name)[chain.slot_of(held)]
    twin.start, twin.end, twin.n_episodes = chain.start, chain.end, chain.n_episodes
    for j, (action, features, reward) in enumerate(episode):
        if j == 0:
            twin.begin_episode(features)
        else:
            twin.append(action, features, reward)
    return twin


def _state_int(state: Mapping[str, Any], key: str) -> int:
    value = state[key]
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) or value < 0:
        raise ChainFormatError(f"chain state: {key} must be an integer >= 0, got {value!r}")
    return int(value)


def _state_column(state: Mapping[str, Any], name: str, n: int, shape: tuple, dtype: np.dtype) -> np.ndarray:
    """``state[name]`` checked against the column's length, trailing shape and dtype kind, cast to ``dtype``."""
    arr = state[name]
    if not isinstance(arr, np.ndarray):
        raise ChainFormatError(f"chain state: {name} must be a numpy array, got {type(arr).__name__}")
    if arr.shape != (n,) + shape:
        raise ChainFormatError(f"chain state: {name} has shape {arr.shape}, expected {(n,) + shape} (end - start = {n})")
    if name == "features":
        if arr.dtype != dtype:
            raise ChainFormatError(f"chain state: features has dtype {arr.dtype}, expected the feature_dtype {dtype}")
        return arr
    kinds = {"b": "b", "i": "iu", "u": "iu", "f": "f"}[dtype.kind]
    if arr.dtype.kind not in kinds:
        raise ChainFormatError(f"chain state: {name} has dtype {arr.dtype}, expected {dtype}")
    if arr.dtype.kind == "f" and not np.isfinite(arr).all():
        raise ChainFormatError(f"chain state: {name} contains NaN or infinity")
    cast = arr.astype(dtype)
    if not np.array_equal(cast, arr):
        raise ChainFormatError(f"chain state: {name} has values that do not fit {dtype}")
    return cast


def _check_consistency(columns: dict[str, np.ndarray], start: int, n_episodes: int, n_actions: int) -> None:
    """The invariants the chain's own writes keep, so a state that breaks one did not come from a chain."""
    actions, episodes, terminals = columns["actions"], columns["episodes"], columns["terminals"]
    if actions.shape[0] == 0:
        if n_episodes:
            raise ChainFormatError(f"chain state: n_episodes = {n_episodes} but no instance is held")
        return
    if actions.min() < -1 or actions.max() >= n_actions:
        raise ChainFormatError(f"chain state: actions outside -1..{n_actions - 1}")
    if start == 0 and actions[0] != -1:
        raise ChainFormatError("chain state: actions[0] must be -1 (the first instance opens an episode)")
    opens = actions[1:] == -1
    if (np.diff(episodes.astype(np.int64)) != opens).any():
        raise ChainFormatError("chain state: episodes must count the episode starts (+1 exactly where the action is -1)")
    if episodes[-1] != n_episodes - 1 or episodes[0] < 0:
        raise ChainFormatError(f"chain state: episodes end at {episodes[-1]}, but n_episodes = {n_episodes}")
    if (terminals[:-1] & ~opens).any():
        raise ChainFormatError("chain state: terminals marks an instance that a non-start instance follows")
