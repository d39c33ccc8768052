"""Hard-match history metrics: NSM (McCallum 1995) and WNNM (Ribeiro & Hemerly 1999).

Both have ``cond(i, t)`` = "a hashable key of ``s_i`` equals that of
``s_t``", so ``d_t`` is non-zero only on ``C_t``, the stored instances with
the newest instance's key.  A hash index from key to time ids gives
``C_t`` directly, and a step costs O(|C_t|) instead of O(chain):

    d_t[i] = w(i, t) + d_{t-1}[i-1]     for i in C_t   (0 elsewhere)

``d_{t-1}`` is kept in a slot-indexed scratch vector that is non-zero only
on ``C_{t-1}``, so the carry is one gather.  The key includes the action
(with ``match_action=False`` only whether it is -1), and the first instance
of an episode has action -1, so the episode rule ("no carry when ``i`` or
``t`` opens an episode") reduces to "no carry when the newest instance
opens one".

What ``cond`` compares is three switches, ``match_action``,
``match_observation`` and ``match_reward``; every path (the dense step, the
top-K path, the reference) reads them through :meth:`HardMatchMetric.key`
and :meth:`HardMatchMetric.pair_cond`.
"""

from __future__ import annotations

import abc
import math
from types import MappingProxyType
from typing import Mapping, Sequence

import numpy as np

from ibrl.core.errors import ConfigError
from ibrl.metrics.base import _EMPTY_IDS, _EMPTY_VALS, HistoryMetric, _check_flag, _is_number
from ibrl.metrics.float_features import warn_if_float_features
from ibrl.core.state_io import state_class
from ibrl.metrics.top_k_path import HardMatchState, TopKPath


class HardMatchMetric(TopKPath, HistoryMetric):
    """Base of metrics whose ``cond`` is equality of a key: implement the four methods below.

    :meth:`advance` and :meth:`reference_score` are written here once, from
    the key and ``w`` (fast) and from their plain pair versions (reference).
    Bound to a chain (:meth:`bind`), it is a
    :class:`~ibrl.metrics.top_k_path.HardMatchState`: the dense step's
    :class:`HardMatchScratch` and the top-K path's index.
    """

    state_type = HardMatchState

    @abc.abstractmethod
    def key(self, chain, slot: int):
        """A hashable key of the instance in ``slot``: ``cond(i, t)`` holds iff the keys are equal.

        It must include the action (so an episode's first instance, action
        -1, only matches another episode start).
        """

    @abc.abstractmethod
    def weights(self, chain, cand_slots: np.ndarray, slot: int, scratch):
        """``w(i, t)`` for the candidates in ``cand_slots`` (all with the key of ``slot``): a scalar or float64 array.

        ``scratch`` is the bound state's :class:`HardMatchScratch` (what :meth:`start_chain` made).
        """

    def instance_key(self, chain, action: int, features: np.ndarray, reward: float):
        """The key of any instance ``(action, features, reward)``, stored or not (a rollout's): what :meth:`key` returns for a slot holding it.

        Optional: a subclass that implements it lets :meth:`query` use the
        hash index (otherwise queries take the reference fallback).
        """
        raise NotImplementedError

    def instance_weights(self, chain, cand_slots: np.ndarray, features: np.ndarray):
        """``w(i, q)`` for the candidates in ``cand_slots`` against an instance with ``features`` (optional, as :meth:`instance_key`)."""
        raise NotImplementedError

    @abc.abstractmethod
    def pair_cond(self, chain, si: int, st: int) -> bool:
        """``cond(i, t)`` for one pair of slots, written plainly (the reference's own definition)."""

    @abc.abstractmethod
    def pair_weight(self, chain, si: int, st: int) -> float:
        """``w(i, t)`` for one pair of slots, written plainly (the reference's own definition)."""

    #: What ``cond`` compares: the actions, the observation (nsm: every feature; wnnm: the global ones)
    #: and the rewards.  Subclasses take all three as constructor arguments.
    match_action: bool = True
    match_observation: bool = True
    match_reward: bool = False

    def validate(self) -> None:
        super().validate()
        for name in ("match_action", "match_observation", "match_reward"):
            _check_flag(self, name)

    def _action_part(self, action: int) -> int:
        """The action's part of the key: the action, or with ``match_action=False`` only whether it opens an episode (-1) or not (0).

        Whatever ``match_action`` says, an episode's first instance only
        matches another episode's first instance: the carry rule of every
        path (no carry when ``t`` opens an episode) and the suffix index's
        ``min(LCSuf, L_t)`` both rely on it.
        """
        return action if self.match_action else min(action, 0)

    def _pair_base(self, chain, si: int, st: int) -> bool:
        """The action and reward parts of ``cond`` for one pair of slots (the reference's definition)."""
        ai, at = int(chain.actions_buf[si]), int(chain.actions_buf[st])
        same_action = ai == at if self.match_action else (ai == -1) == (at == -1)
        return same_action and (not self.match_reward or chain.rewards_buf[si] == chain.rewards_buf[st])

    def start_chain(self, chain) -> "HardMatchScratch":
        warn_if_float_features(self, chain)
        return HardMatchScratch(chain.physical_size)

    def advance(self, chain, t: int, prev_ids: np.ndarray, prev_scores: np.ndarray,
                scratch: "HardMatchScratch") -> tuple[np.ndarray, np.ndarray]:
        floor = chain.start
        dense = scratch.dense
        if dense.shape[0] < chain.physical_size:
            grown = np.zeros(chain.physical_size, dtype=np.float64)
            grown[: dense.shape[0]] = dense
            scratch.dense = dense = grown
        s_t = chain.slot_of(t)
        key = self.key(chain, s_t)
        index = scratch.index
        entry = index.get(key)
        if entry is None:
            entry = index[key] = [np.empty(4, dtype=np.int64), 0]
            cand = _EMPTY_IDS
        else:
            cand = entry[0][: entry[1]]
            if floor and cand.shape[0] and cand[0] < floor:
                lo = int(np.searchsorted(cand, floor))
                entry[0] = entry[0][lo:].copy() if lo * 2 >= entry[0].shape[0] else entry[0][lo:]
                entry[1] -= lo
                cand = entry[0][: entry[1]]
        if cand.shape[0]:
            cand_slots = chain.slot_of(cand)
            w = self.weights(chain, cand_slots, s_t, scratch)
            if chain.actions_buf[s_t] != -1:
                vals = dense[chain.slot_of(cand - 1)] + w
            else:
                vals = np.broadcast_to(np.asarray(w, dtype=np.float64), cand.shape).copy()
            if prev_ids.shape[0]:
                dense[chain.slot_of(prev_ids)] = 0.0
            dense[cand_slots] = vals
        else:
            if prev_ids.shape[0]:
                dense[chain.slot_of(prev_ids)] = 0.0
            vals = _EMPTY_VALS
        _append_id(entry, t)
        if chain.capacity is not None:
            scratch.since_sweep += 1
            if scratch.since_sweep >= chain.capacity:
                scratch.sweep(chain.start)
        # cand views index memory that later appends never overwrite (they write past n)
        return cand, vals

    # ------------------------------------------------------------ queries
    query_keeps = 1

    def uses_rewards(self) -> bool:
        return bool(self.match_reward)

    def query_advance(self, chain, query, prev_ids, prev_scores, scratch=None):
        """The step's recurrence for a rollout instance: its key's candidates from the hash index of ``scratch`` (read, never written)."""
        if type(self).instance_key is HardMatchMetric.instance_key:
            return super().query_advance(chain, query, prev_ids, prev_scores)
        action, features, reward = query.newest
        entry = scratch.index.get(self.instance_key(chain, action, features, reward))
        if entry is None:
            return _EMPTY_IDS, _EMPTY_VALS
        cand = entry[0][: entry[1]]
        if chain.start and cand.shape[0] and cand[0] < chain.start:  # evicted ids the index still lists
            cand = cand[int(np.searchsorted(cand, chain.start)):]
        if not cand.shape[0]:
            return _EMPTY_IDS, _EMPTY_VALS
        w = self.instance_weights(chain, chain.slot_of(cand), features)
        if action == -1:
            return cand, np.broadcast_to(np.asarray(w, dtype=np.float64), cand.shape).copy()
        carried = np.zeros(cand.shape[0])  # d_{q,t-1}[i-1], 0 where i-1 did not match
        if prev_ids.shape[0]:
            at = np.minimum(np.searchsorted(prev_ids, cand - 1), prev_ids.shape[0] - 1)
            hit = prev_ids[at] == cand - 1
            carried[hit] = prev_scores[at[hit]]
        return cand, carried + w

    def index_scratch(self, chain, cached: "HardMatchScratch | None" = None) -> "HardMatchScratch":
        """A :class:`HardMatchScratch` holding only the hash index of ``chain``'s held instances (what queries read).

        For a bound state whose top-K path took over (it keeps no hash
        index): O(chain) the first time.  ``cached``, one made for the same
        chain earlier, is extended by the instances appended since (on a
        chain without a capacity; an evicting chain's is rebuilt, so it
        stays bounded).
        """
        extend = cached is not None and cached.end < chain.end and chain.capacity is None
        scratch = cached if extend else HardMatchScratch(0)
        for u in range(cached.end if extend else chain.start, chain.end):
            key = self.key(chain, chain.slot_of(u))
            entry = scratch.index.get(key)
            if entry is None:
                entry = scratch.index[key] = [np.empty(4, dtype=np.int64), 0]
            _append_id(entry, u)
        scratch.end = chain.end
        return scratch

    def reference_score(self, chain, i: int, t: int) -> float:
        total = 0.0
        while i >= chain.start:
            si, st = chain.slot_of(i), chain.slot_of(t)
            if not self.pair_cond(chain, si, st):
                break
            total += self.pair_weight(chain, si, st)
            if chain.actions_buf[si] == -1 or chain.actions_buf[st] == -1:
                break
            i, t = i - 1, t - 1
        return total


@state_class
class HardMatchScratch:
    """The dense step's per-chain state: the hash index (key -> ``[time ids buffer, count]``) and ``d_{t-1}`` by slot.

    ``dense`` is non-zero only on the previous step's candidates (the carry
    is one gather); ``since_sweep`` counts steps since evicted ids were last
    dropped from the index.  A metric may keep more here (wnnm: its packed
    local features).  In state files the index is stored as arrays and
    ``dense`` as its non-zero entries.
    """

    def __init__(self, size: int):
        self.index: dict = {}
        self.dense = np.zeros(size, dtype=np.float64)
        self.since_sweep = 0
        self.end = 0  # for a query's index (HardMatchMetric.index_scratch): the chain's end it covers

    def sweep(self, floor: int) -> None:
        """Drop evicted ids from every key (amortised O(1) per step), so memory stays bounded."""
        self.since_sweep = 0
        index = self.index
        for key in list(index):
            buf, n = index[key]
            lo = int(np.searchsorted(buf[:n], floor))
            if lo == n:
                del index[key]
            elif lo:
                index[key] = [buf[lo:n].copy(), n - lo]

    def index_size(self) -> int:
        """Number of time ids held by the hash index (for memory accounting)."""
        return sum(entry[1] for entry in self.index.values())

    def nbytes(self) -> int:
        """Bytes of the index buffers and the scratch arrays."""
        packed = self.__dict__.get("packed")
        return (sum(entry[0].nbytes for entry in self.index.values()) + self.dense.nbytes
                + (packed.nbytes if packed is not None else 0))

    def __getstate__(self) -> dict:
        # Compact for state files (and deepcopies): the index as arrays (its keys column by column, each
        # key's id count, the ids in key order) instead of a growth buffer per key, and the dense scores
        # as their nonzero entries.  __setstate__ rebuilds both exactly.
        return {**self.__dict__, "index": pack_index(self.index), "dense": pack_dense(self.dense)}

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self.index = unpack_index(state["index"])
        self.dense = unpack_dense(state["dense"])


def pack_index(index: dict) -> dict:
    """A hash index as arrays (see :meth:`HardMatchScratch.__getstate__`)."""
    counts = np.array([n for _, n in index.values()], dtype=np.int64)
    ids = np.concatenate([buf[:n] for buf, n in index.values()]) if index else np.empty(0, dtype=np.int64)
    return {"keys": _pack_keys(list(index)), "counts": _narrow(counts), "ids": _narrow(ids)}


def unpack_index(packed: dict) -> dict:
    counts = packed["counts"].astype(np.int64)
    ids = packed["ids"].astype(np.int64)
    ends = np.cumsum(counts).tolist()
    return {key: [ids[end - n:end].copy(), n] for key, n, end in zip(_unpack_keys(packed["keys"]), counts.tolist(), ends)}


def pack_dense(dense: np.ndarray) -> dict:
    slots = np.flatnonzero(dense)
    return {"size": dense.shape[0], "slots": slots, "values": dense[slots]}


def unpack_dense(sparse: dict) -> np.ndarray:
    dense = np.zeros(int(sparse["size"]), dtype=np.float64)
    dense[sparse["slots"]] = sparse["values"]
    return dense


def _append_id(entry: list, t: int) -> None:
    """Append time id ``t`` to an index entry ``[ids buffer, count]``, doubling the buffer when full."""
    buf, n = entry
    if n == buf.shape[0]:
        grown = np.empty(max(4, 2 * n), dtype=np.int64)
        grown[:n] = buf
        entry[0] = buf = grown
    buf[n] = t
    entry[1] = n + 1


def _narrow(ints: np.ndarray) -> np.ndarray:
    """``ints`` (int64) in the smallest integer dtype that holds them (for state files)."""
    if ints.shape[0] == 0:
        return ints
    return ints.astype(np.result_type(np.min_scalar_type(int(ints.min())), np.min_scalar_type(int(ints.max()))))


def _pack_column(values: list):
    """One position of the index keys as an array: ints, floats, equal-width bytes or equal-length int tuples."""
    first = type(values[0])
    if first is int and all(type(v) is int for v in values):
        return {"kind": "int", "data": _narrow(np.array(values, dtype=np.int64))}
    if first is float and all(type(v) is float for v in values):
        return {"kind": "float", "data": np.array(values, dtype=np.float64)}
    if first is bytes and all(type(v) is bytes for v in values) and len({len(v) for v in values}) == 1:
        return {"kind": "bytes", "width": len(values[0]), "data": np.frombuffer(b"".join(values), dtype=np.uint8)}
    if first is tuple and all(type(v) is tuple for v in values) and len({len(v) for v in values}) == 1 and \
            all(type(x) is int for v in values for x in v):
        return {"kind": "int_tuple", "width": len(values[0]),
                "data": _narrow(np.array(values, dtype=np.int64).reshape(-1))}
    return None


def _pack_keys(keys: list):
    """The index keys (tuples of one shape, as :meth:`HardMatchMetric.key` makes them) column by column, else as is."""
    if keys and all(type(k) is tuple for k in keys) and len({len(k) for k in keys}) == 1:
        columns = [_pack_column([k[i] for k in keys]) for i in range(len(keys[0]))]
        if all(c is not None for c in columns):
            return {"n": len(keys), "columns": columns}
    return keys


def _unpack_keys(packed) -> list:
    if isinstance(packed, list):
        return packed
    columns = []
    for c in packed["columns"]:
        data = c["data"]
        if c["kind"] == "int":
            columns.append(data.astype(np.int64).tolist())
        elif c["kind"] == "float":
            columns.append(data.tolist())
        elif c["kind"] == "bytes":
            blob, w = data.tobytes(), int(c["width"])
            columns.append([blob[i:i + w] for i in range(0, len(blob), w)])
        else:
            rows = data.astype(np.int64).reshape(int(packed["n"]), int(c["width"])).tolist()
            columns.append([tuple(r) for r in rows])
    return list(zip(*columns)) if columns else [() for _ in range(int(packed["n"]))]


class NSMMetric(HardMatchMetric):
    """McCallum's Nearest Sequence Memory match length.

    ``cond(i, t)``: actions equal (if ``match_action``), every observation
    feature equal (if ``match_observation``) and rewards equal (if
    ``match_reward``); ``w = 1``.  The score is the number of consecutive
    matching instances ending at ``(i, t)``.

    Parameters: ``match_action``, ``match_observation``, ``match_reward``
    (bools, default True): what ``cond`` compares (see "What a match
    compares" in ``docs/concepts.md``; at least one must be True, and an
    episode's first instance only ever matches another episode's first
    instance); ``include_current`` (bool, default True): the newest instance
    takes part in the match (False: the paper's literal indices, see
    :mod:`ibrl.metrics.base`).
    """

    def __init__(self, match_reward: bool = True, include_current: bool = True, match_action: bool = True,
                 match_observation: bool = True):
        self.match_reward = match_reward
        self.include_current = include_current
        self.match_action = match_action
        self.match_observation = match_observation

    def validate(self) -> None:
        super().validate()
        if not (self.match_action or self.match_observation or self.match_reward):
            raise ConfigError("nsm: match_action, match_observation and match_reward are all False: every pair "
                              "would match; set at least one")

    def key(self, chain, slot: int):
        return self.instance_key(chain, int(chain.actions_buf[slot]), chain.features_buf[slot],
                                 chain.rewards_buf[slot])

    def instance_key(self, chain, action, features, reward):
        action = self._action_part(action)
        if self.match_observation:
            if self.match_reward:
                return (action, features.tobytes(), float(reward))
            return (action, features.tobytes())
        return (action, float(reward)) if self.match_reward else (action,)

    def weights(self, chain, cand_slots, slot, scratch):
        return 1.0

    def instance_weights(self, chain, cand_slots, features):
        return 1.0

    def uniform_weight(self, chain) -> float:
        return 1.0

    def pair_weight(self, chain, si, st):
        return 1.0

    def pair_cond(self, chain, si, st):
        return self._pair_base(chain, si, st) and (
            not self.match_observation
            or all(chain.features_buf[si, f] == chain.features_buf[st, f] for f in range(chain.n_features))
        )

    def scores_are_positive(self) -> bool:
        return True


class WNNMMetric(HardMatchMetric):
    """Ribeiro & Hemerly's weighted nearest-neighbour match.

    Features split into *global* ones (coarse position, compass: must be
    equal) and *local* ones (sensor readings: counted).  ``cond(i, t)``:
    actions equal (if ``match_action``), all global features equal (if
    ``match_observation``) and rewards equal (if ``match_reward``);
    ``w(i, t) = base_weight + local_weight * n(i, t)`` with ``n`` the
    number of equal local features.  The defaults (1.0, 0.5) give global
    similarity twice the weight of local similarity, as in the paper.

    ``global_features=None`` takes the indices the chain carries (set from
    the environment's marking).  If the env marks none either, **every
    feature is global**: ``cond`` is then NSM's exact match of the
    observation and ``w = base_weight``, so WNNM runs on any env, keeps the
    O(|C_t|) hard-match step and the exact top-K path, and differs from NSM
    by its update rule (and ``match_reward=False``).  The other choice, no
    feature global, makes every instance with the same action a candidate
    (O(N) per step) and lets a history that shares no feature score
    ``base_weight`` per step: on an env whose features are not marked,
    nothing says which ones a partial match may ignore.  Give the split
    explicitly (``global_features=[...]``, ``[]`` for none) where it is known.
    Indices outside the chain's features raise ConfigError in
    :meth:`check_chain` (which an InstanceAgent calls when it is built).

    ``match_observation=False`` compares no feature in ``cond``: every
    feature is then local (counted in ``w``), the same as
    ``global_features=[]`` (giving both non-empty ``global_features`` and
    ``match_observation=False`` is a ConfigError).  ``base_weight``,
    ``local_weight`` must be finite and >= 0 (ConfigError at construction
    otherwise); ``match_action`` (default True), ``match_reward`` (default
    False) and ``include_current`` as for :class:`NSMMetric`.
    """

    #: A memo of :meth:`_resolve` (a function of the parameters and the chain's settings, not running state):
    #: (chain uid, global feature indices as an array and as a list).
    _resolved: tuple | None = None

    def __init__(
        self,
        global_features: Sequence[int] | None = None,
        base_weight: float = 1.0,
        local_weight: float = 0.5,
        match_reward: bool = False,
        include_current: bool = True,
        match_action: bool = True,
        match_observation: bool = True,
    ):
        self.global_features = global_features
        self.base_weight = base_weight
        self.local_weight = local_weight
        self.match_reward = match_reward
        self.include_current = include_current
        self.match_action = match_action
        self.match_observation = match_observation

    def validate(self) -> None:
        super().validate()
        for name in ("base_weight", "local_weight"):
            value = getattr(self, name)
            if not (_is_number(value) and math.isfinite(value) and value >= 0):
                raise ConfigError(f"wnnm: {name} must be a finite number >= 0 (scores are non-negative), got {value!r}")
        if self.global_features is not None:
            try:
                glob = list(self.global_features)
            except TypeError:
                glob = None
            if glob is None or not all(isinstance(g, (int, np.integer)) and not isinstance(g, bool) and g >= 0 for g in glob):
                raise ConfigError(
                    f"wnnm: global_features must be None or a list of feature indices >= 0, got {self.global_features!r}"
                )
            if glob and not self.match_observation:
                raise ConfigError(f"wnnm: global_features={glob!r} with match_observation=False: no feature is compared "
                                  "then (every feature is local); pass one of the two")

    def check_chain(self, chain) -> None:
        """Raise now what the first step on ``chain`` would: global feature indices outside it.

        :class:`~ibrl.agents.InstanceAgent` calls this when it builds its
        chain, so an agent that cannot run fails at construction.

        Raises
        ------
        ConfigError
            If an index of ``global_features`` is outside the chain's features.
        """
        self._global_indices(chain)

    def _global_indices(self, chain) -> list[int]:
        if not self.match_observation:
            return []
        glob = self.global_features if self.global_features is not None else chain.global_features
        if glob is None:  # nothing marked: every feature global (see the class docstring)
            return list(range(chain.n_features))
        glob = sorted(set(int(g) for g in glob))
        bad = [g for g in glob if not 0 <= g < chain.n_features]
        if bad:
            raise ConfigError(f"wnnm: global_features {bad} outside the chain's {chain.n_features} features "
                              f"(0..{chain.n_features - 1})")
        return glob

    def _resolve(self, chain) -> np.ndarray:
        """The global feature indices for ``chain`` (checked against it once per chain)."""
        return self._resolved_for(chain)[1]

    def _resolved_for(self, chain) -> tuple:
        cached = self._resolved
        if cached is None or cached[0] != chain.uid:
            idx = np.asarray(self._global_indices(chain), dtype=np.int64)
            cached = self._resolved = (chain.uid, idx, idx.tolist())
        return cached

    def start_chain(self, chain) -> "HardMatchScratch":
        scratch = super().start_chain(chain)
        glob = self._resolve(chain).tolist()
        local = [f for f in range(chain.n_features) if f not in set(glob)]
        levels = chain.feature_levels
        # With few integer codes, pack each instance's local features into one-hot bits of a
        # uint64: the number of equal local features is then popcount(bits_i & bits_t).
        scratch.offsets = None
        if levels is not None and local and sum(levels[f] for f in local) <= 64:
            offsets, acc = [], 0
            for f in local:
                offsets.append(acc)
                acc += levels[f]
            scratch.offsets = offsets
            scratch.local_list = local
            scratch.packed = np.zeros(chain.physical_size, dtype=np.uint64)
            scratch.table = self.base_weight + self.local_weight * np.arange(len(local) + 1, dtype=np.float64)
        return scratch

    def advance(self, chain, t: int, prev_ids: np.ndarray, prev_scores: np.ndarray,
                scratch: HardMatchScratch) -> tuple[np.ndarray, np.ndarray]:
        offsets = scratch.offsets
        if offsets is not None:
            packed = scratch.packed
            if packed.shape[0] < chain.physical_size:
                grown = np.zeros(chain.physical_size, dtype=np.uint64)
                grown[: packed.shape[0]] = packed
                scratch.packed = packed = grown
            s_t = chain.slot_of(t)
            row = chain.features_buf[s_t].tolist()  # one call; Python indexing beats fancy indexing here
            packed[s_t] = sum(1 << (o + row[f]) for o, f in zip(offsets, scratch.local_list))
        return super().advance(chain, t, prev_ids, prev_scores, scratch)

    def uniform_weight(self, chain) -> float | None:
        """``base_weight`` when no local feature can add to it (the chain has none, or ``local_weight == 0``), else None."""
        if chain.n_features == len(self._resolve(chain)) or self.local_weight == 0:
            return float(self.base_weight)  # what the dense path adds: base + local * 0
        return None

    def local_weights(self, chain) -> tuple[np.ndarray, np.ndarray] | None:
        """``(local feature indices, base + local_weight * arange(n_local + 1))``: the dense path's own weight table."""
        glob = set(self._resolve(chain).tolist())
        local = [f for f in range(chain.n_features) if f not in glob]
        table = self.base_weight + self.local_weight * np.arange(len(local) + 1, dtype=np.float64)
        return np.asarray(local, dtype=np.int64), table

    def key(self, chain, slot: int):
        return self.instance_key(chain, int(chain.actions_buf[slot]), chain.features_buf[slot],
                                 chain.rewards_buf[slot])

    def instance_key(self, chain, action, features, reward):
        row = features.tolist()
        g = tuple([row[f] for f in self._resolved_for(chain)[2]])
        action = self._action_part(action)
        if self.match_reward:
            return (action, g, float(reward))
        return (action, g)

    def weights(self, chain, cand_slots, slot, scratch):
        if scratch.offsets is not None:
            return scratch.table[np.bitwise_count(scratch.packed[cand_slots] & scratch.packed[slot])]
        return self.instance_weights(chain, cand_slots, chain.features_buf[slot])

    def instance_weights(self, chain, cand_slots, features):
        # global features are equal within a key, so "equal local" = "equal overall" - n_global
        equal = (chain.features_buf[cand_slots] == features).sum(axis=1) - self._resolve(chain).shape[0]
        return self.base_weight + self.local_weight * equal

    def scores_are_positive(self) -> bool:
        return self.base_weight > 0

    def pair_cond(self, chain, si, st):
        return self._pair_base(chain, si, st) and all(
            chain.features_buf[si, f] == chain.features_buf[st, f] for f in self._resolve(chain).tolist())

    def pair_weight(self, chain, si, st):
        glob = set(self._resolve(chain).tolist())
        equal = sum(
            1
            for f in range(chain.n_features)
            if f not in glob and chain.features_buf[si, f] == chain.features_buf[st, f]
        )
        return self.base_weight + self.local_weight * equal

