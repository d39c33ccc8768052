"""Hard-match history metrics: NSM (McCallum 1995) and WNNM (Ribeiro & Hemerly 1999).

Both have ``cond(i, t)`` = "a hashable key of ``s_i`` equals that of
``s_t``", so ``d_t`` is non-zero only on ``C_t``, the stored instances with
the newest instance's key.  A hash index from key to time ids gives
``C_t`` directly, and a step costs O(|C_t|) instead of O(chain):

    d_t[i] = w(i, t) + d_{t-1}[i-1]     for i in C_t   (0 elsewhere)

``d_{t-1}`` is kept in a slot-indexed scratch vector that is non-zero only
on ``C_{t-1}``, so the carry is one gather.  The key includes the action,
and the first instance of an episode has action -1, so the episode rule
("no carry when ``i`` or ``t`` opens an episode") reduces to "no carry when
the newest instance opens one".
"""

from __future__ import annotations

import abc
import math
from typing import Sequence

import numpy as np

from ibrl.core.errors import ConfigError, MetricStateError
from ibrl.core.protocols import Neighbourhood
from ibrl.metrics.base import _EMPTY_IDS, _EMPTY_VALS, HistoryMetric, _check_flag, _is_number
from ibrl.metrics.float_features import warn_if_float_features
from ibrl.metrics import _topk_kernels
from ibrl.metrics.array_suffix_index import ArraySuffixIndex
from ibrl.metrics.suffix_index import SuffixIndex


class HardMatchMetric(HistoryMetric):
    """Base of metrics whose ``cond`` is equality of a key: implement the four methods below.

    :meth:`advance` and :meth:`reference_score` are written here once, from
    the key and ``w`` (fast) and from their plain pair versions (reference).
    """

    @abc.abstractmethod
    def key(self, chain, slot: int):
        """A hashable key of the instance in ``slot``: ``cond(i, t)`` holds iff the keys are equal.

        It must include the action (so an episode's first instance, action
        -1, only matches another episode start).
        """

    @abc.abstractmethod
    def weights(self, chain, cand_slots: np.ndarray, slot: int):
        """``w(i, t)`` for the candidates in ``cand_slots`` (all with the key of ``slot``): a scalar or float64 array."""

    @abc.abstractmethod
    def pair_cond(self, chain, si: int, st: int) -> bool:
        """``cond(i, t)`` for one pair of slots, written plainly (the reference's own definition)."""

    @abc.abstractmethod
    def pair_weight(self, chain, si: int, st: int) -> float:
        """``w(i, t)`` for one pair of slots, written plainly (the reference's own definition)."""

    def start_chain(self, chain) -> None:
        warn_if_float_features(self, chain)
        self._index: dict = {}
        self._dense = np.zeros(chain.physical_size, dtype=np.float64)
        self._since_sweep = 0

    def __getstate__(self) -> dict:
        # Compact for state files (and deepcopies): the index as arrays (its keys column by column, each
        # key's id count, the ids in key order) instead of a growth buffer per key, and the dense scores
        # as their nonzero entries.  __setstate__ rebuilds both exactly.
        state = dict(self.__dict__)
        index = state.get("_index")
        if index is not None:
            counts = np.array([n for _, n in index.values()], dtype=np.int64)
            ids = np.concatenate([buf[:n] for buf, n in index.values()]) if index else np.empty(0, dtype=np.int64)
            state["_index"] = {"keys": _pack_keys(list(index)), "counts": _narrow(counts), "ids": _narrow(ids)}
        dense = state.get("_dense")
        if dense is not None:
            slots = np.flatnonzero(dense)
            state["_dense"] = {"size": dense.shape[0], "slots": slots, "values": dense[slots]}
        return state

    def __setstate__(self, state: dict) -> None:
        state = dict(state)
        top = state.get("_top_k_state")
        if top is not None and "weight" not in top:
            # written before the state kept its weights: rebuilt from the chain at the next top_k (same answers)
            del state["_top_k_state"]
        packed = state.get("_index")
        if packed is not None:
            counts = packed["counts"].astype(np.int64)
            ids = packed["ids"].astype(np.int64)
            ends = np.cumsum(counts).tolist()
            state["_index"] = {key: [ids[end - n:end].copy(), n]
                               for key, n, end in zip(_unpack_keys(packed["keys"]), counts.tolist(), ends)}
        sparse = state.get("_dense")
        if sparse is not None:
            dense = np.zeros(int(sparse["size"]), dtype=np.float64)
            dense[sparse["slots"]] = sparse["values"]
            state["_dense"] = dense
        self.__dict__.update(state)

    def advance(self, chain, t: int, prev_ids: np.ndarray, prev_scores: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        floor = chain.start
        if self._dense.shape[0] < chain.physical_size:
            grown = np.zeros(chain.physical_size, dtype=np.float64)
            grown[: self._dense.shape[0]] = self._dense
            self._dense = grown
        s_t = chain.slot_of(t)
        key = self.key(chain, s_t)
        entry = self._index.get(key)
        if entry is None:
            entry = self._index[key] = [np.empty(4, dtype=np.int64), 0]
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
            w = self.weights(chain, cand_slots, s_t)
            if chain.actions_buf[s_t] != -1:
                vals = self._dense[chain.slot_of(cand - 1)] + w
            else:
                vals = np.broadcast_to(np.asarray(w, dtype=np.float64), cand.shape).copy()
            if prev_ids.shape[0]:
                self._dense[chain.slot_of(prev_ids)] = 0.0
            self._dense[cand_slots] = vals
        else:
            if prev_ids.shape[0]:
                self._dense[chain.slot_of(prev_ids)] = 0.0
            vals = _EMPTY_VALS
        buf, n = entry
        if n == buf.shape[0]:
            grown = np.empty(max(4, 2 * n), dtype=np.int64)
            grown[:n] = buf
            entry[0] = buf = grown
        buf[n] = t
        entry[1] = n + 1
        if chain.capacity is not None:
            self._since_sweep += 1
            if self._since_sweep >= chain.capacity:
                self._sweep(chain.start)
        # cand views index memory that later appends never overwrite (they write past n)
        return cand, vals

    def _sweep(self, floor: int) -> None:
        """Drop evicted ids from every key (amortised O(1) per step), so memory stays bounded."""
        self._since_sweep = 0
        for key in list(self._index):
            buf, n = self._index[key]
            lo = int(np.searchsorted(buf[:n], floor))
            if lo == n:
                del self._index[key]
            elif lo:
                self._index[key] = [buf[lo:n].copy(), n - lo]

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

    # ------------------------------------------------------------ top-K path
    def uniform_weight(self, chain) -> float | None:
        """``w`` if every matching pair in ``chain`` has the same weight (the score is then a function of the match length), else None.

        Default None: :meth:`top_k` then asks :meth:`local_weights`.
        """
        return None

    def local_weights(self, chain) -> tuple[np.ndarray, np.ndarray] | None:
        """``(local, table)`` when ``w(i, t) = table[number of equal features among local]``, else None.

        ``local`` (int64) are feature indices, ``table`` (float64, non-decreasing)
        the weights by count.  The top-K path then scores runs exactly and
        prunes with the bound ``m * table[-1]``.  Default None.
        """
        return None

    def _start_keys(self, chain) -> None:
        """Prepare :meth:`key` for ``chain`` without touching the dense path's state (default: nothing)."""

    #: Which suffix index the top-K path builds: None (default) the compiled one when numba is
    #: installed (and ``IBRL_NO_NUMBA`` unset), False the pure-Python one, True the compiled one
    #: (ImportError without numba).  Both give the same answers.
    top_k_compiled: bool | None = None

    #: The top-K path takes over once the dense path's mean number of candidates per step (a
    #: running mean over about 256 steps) exceeds this; 0: from the first call.  None (default):
    #: 512, from the measurements in ``benchmarks/bench_metrics.py``: below it the dense path
    #: is about as fast (the compiled index is at most ~10% faster on the benchmark stream; the
    #: pure-Python one and the evicting path's merge are slower) and holds ~45 B less per
    #: instance; never for the pure-Python index with weights that vary (wnnm with local
    #: features), whose level scoring in Python is slower than the dense path.
    top_k_after_candidates: float | None = None

    def top_k(self, chain, k: int, pool: str) -> Neighbourhood | None:
        """The neighbourhood ``TopKSelector(k, pool).select(chain, *self.sparse_scores(chain))`` returns, or None.

        Same ids, scores, order and tie rule (ties towards the most recent),
        computed from a suffix index over the chain's key symbols
        (:class:`~ibrl.metrics.suffix_index.SuffixIndex`, or its compiled
        twin :class:`~ibrl.metrics.array_suffix_index.ArraySuffixIndex` when numba
        is installed) without scoring every candidate.  When the score is a
        function of the match length (:meth:`uniform_weight`) a level
        yields its most recent positions only; with weights that vary
        (:meth:`local_weights`, wnnm with local features) each level is
        scored exactly until the bound ``m * max weight`` of the next
        level falls below the K-th held score.

        On a chain with a ``capacity`` a held instance's score may depend
        on evicted instances (see :mod:`ibrl.metrics.base`); with a uniform
        weight the path stays exact by rebuilding the index every
        ``capacity`` steps from the held window and carrying the match
        lengths that reach back past the window's start (see
        :meth:`_top_k_evicting`).

        Declines (returns None, the caller then takes the dense path) with
        ``include_current=False``, with weights that are neither (or all
        zero), with more than 512 cache slots per index state
        (``n_pools * (k + 1)``), and for varying weights (wnnm with local
        features) on a chain with a capacity: their run scores read the
        features of evicted instances.  It also declines while the stream
        is not aliased enough to pay for the index: until the dense path's
        mean candidate count exceeds :attr:`top_k_after_candidates` (it
        runs the dense path itself to count them).  Then it builds the index from the whole chain, drops
        the dense path's state (a later ``scores()`` rebuilds it) and
        answers from then on.  Both paths are exact, so the switch changes
        no result.  Incremental when called after every append (the index
        catches up lazily).
        """
        state = self.__dict__.get("_top_k_state")
        if (state is None or state["uid"] != chain.uid or state["request"] != (k, pool) or state["t"] >= chain.end
                or not self.include_current):
            state = self._top_k_begin(chain, k, pool)
            if state is None:
                return None
        per_action = pool == "per_action"
        if chain.capacity is not None:
            return self._top_k_evicting(chain, state, k, per_action, state["weight"])
        index, local, newest = state["index"], state["local"], chain.end - 1
        if state["compiled"]:
            # the usual step: one new instance, added and queried in one kernel call
            symbol = previous_pool = -1
            if state["t"] < newest:
                if state["t"] < newest - 1:
                    self._top_k_catch_up(chain, state, per_action, newest - 1)
                symbol, previous_pool = self._top_k_symbol(chain, state, newest, per_action)
            episode_length = newest - state["episode_start"] + 1
            if local is None:
                ids, scores, cut, state["levels"] = index.step(symbol, previous_pool, episode_length, state["levels"],
                                                               state["weight"])
            else:
                ids, scores, cut = index.step_local(symbol, previous_pool, episode_length, chain.features_buf, *local)
            if not per_action:
                n = cut[1]
                if n < ids.shape[0]:
                    ids, scores = ids[:n], scores[:n]
                return Neighbourhood.from_flat(ids, scores, cut, True, chain.n_actions)
            return Neighbourhood.from_flat(ids, scores, cut, False, chain.n_actions)
        if state["t"] < newest:
            self._top_k_catch_up(chain, state, per_action, newest)
        episode_length = newest - state["episode_start"] + 1
        if local is None:
            held = index.query(episode_length, state["level_scores"], state["weight"])
        else:
            held = index.query_local(episode_length, _run_scorer(chain, *local), float(local[1][-1]))
        return _neighbourhood(held, k, per_action, chain.n_actions)

    def _top_k_begin(self, chain, k: int, pool: str) -> dict | None:
        """The top-K state for ``(chain, k, pool)``, built now (from the whole chain), or None to decline (see :meth:`top_k`)."""
        per_action = pool == "per_action"
        if not self.include_current or len(chain) == 0 or (chain.n_actions if per_action else 1) * (k + 1) > 512:
            return None
        w = self.uniform_weight(chain)
        local = None
        if w is None:
            cached = self.__dict__.get("_top_k_local")
            if cached is None or cached[0] != chain.uid:
                cached = self._top_k_local = (chain.uid, self.local_weights(chain))
            local = cached[1]
            if local is None or not local[1][-1] > 0 or chain.capacity is not None:
                return None
        elif not w > 0:
            return None
        after = self.top_k_after_candidates
        if after is None:
            after = 512.0 if local is None or self._top_k_compiled() else math.inf
        if after > 0 and self.__dict__.get("_top_k_chosen") != (k, pool) and not self._aliased_enough(chain, after):
            return None
        self._top_k_chosen = (k, pool)  # plain data: after a restore, rebuild without waiting again
        state = self._top_k_state = self._start_top_k(chain, k, pool)
        state["weight"], state["local"] = w, local
        for name in ("_uid", "_index", "_dense", "_packed", "_cur_ids", "_cur_vals", "_prev_ids", "_prev_vals"):
            # the dense path's state, rebuilt (from chain.start) if ever asked for again
            self.__dict__.pop(name, None)
        return state

    def _top_k_symbol(self, chain, state: dict, u: int, per_action: bool) -> tuple[int, int]:
        """``(symbol of instance u, pool of instance u - 1)``; notes an episode start and that ``u`` is seen."""
        slot = chain.slot_of(u)
        action = int(chain.actions_buf[slot])
        if action == -1:
            state["episode_start"] = u
        k_u = self.key(chain, slot)
        symbols = state["symbols"]
        symbol = symbols.get(k_u)
        if symbol is None:
            symbol = symbols[k_u] = len(symbols)
        state["t"] = u
        return symbol, (action if per_action else 0)

    def _top_k_catch_up(self, chain, state: dict, per_action: bool, upto: int) -> None:
        """Add every instance appended since the index last saw the chain, up to time id ``upto``."""
        index = state["index"]
        for u in range(state["t"] + 1, upto + 1):
            index.add(*self._top_k_symbol(chain, state, u, per_action))

    # ------------------------------------------------------- with eviction
    # The index covers the time ids base .. newest (its position q is time id base + q).  Every
    # ``capacity`` steps it is rebuilt from the held window.  A held candidate i whose match with t
    # reaches back to ``base`` has its true length (the unbounded twin's, as the dense path keeps
    # it) cut there; the rest is carry[t - i - 1] = the match of base - 1 with t - (i - base + 1),
    # a pair from before the window, measured while base - 1 was still indexed (see below).  Those
    # candidates are the owned states on the newest's suffix-link path, so a query walks it once.
    def _top_k_evicting(self, chain, state: dict, k: int, per_action: bool, w: float) -> Neighbourhood:
        """The top-K neighbourhood on an evicting chain (uniform weight ``w``); see the comment above."""
        if "carry" not in state:  # the window first seen is the whole history (as for a fresh dense path)
            cap = chain.capacity
            state.update(base=chain.start, carry=np.zeros(cap, dtype=np.int64), next_carry=np.zeros(cap, dtype=np.int64),
                         next_base=chain.newest + 1, rebuild_at=chain.newest + cap, boundary_state=-1)
        if state["t"] + 1 < chain.start:
            raise MetricStateError(f"{type(self).__name__}.top_k: fell behind an evicting chain (last saw time id "
                                   f"{state['t']}, chain now holds {chain.start}..{chain.newest}); call it after every append")
        for u in range(state["t"] + 1, chain.end):
            self._evicting_add(chain, state, u, per_action)
        index, base, carry, t = state["index"], state["base"], state["carry"], chain.newest
        episode_length = t - state["episode_start"] + 1
        level_scores = state["level_scores"]
        held_ids, held_scores = index.query(episode_length, level_scores, w, chain.start - base)
        held = [sorted(zip(scores, (base + i for i in ids)), reverse=True) for ids, scores in zip(held_ids, held_scores)]
        for q in index.path_positions():  # longest first
            i, reach = base + q, q + 1
            if i < chain.start:
                break
            extra = int(carry[t - i - 1]) if reach < episode_length else 0
            if not extra:
                continue
            pool = int(chain.actions_buf[chain.slot_of(i + 1)]) if per_action else 0
            if pool < 0:
                continue
            m = reach + extra
            while len(level_scores) <= m:
                level_scores.append(level_scores[-1] + w)
            mine = [entry for entry in held[pool] if entry[1] != i]
            mine.append((level_scores[m], i))
            mine.sort(reverse=True)
            held[pool] = mine[: index.cache]
        return _neighbourhood(([[i for _, i in h] for h in held], [[s for s, _ in h] for h in held]), k, per_action,
                              chain.n_actions)

    def _evicting_add(self, chain, state: dict, u: int, per_action: bool) -> None:
        """Add instance ``u``: rebuild when due, else extend and measure the carry of the next window."""
        symbol, pool = self._top_k_symbol(chain, state, u, per_action)
        if u == state["rebuild_at"]:
            # the new window: next_base .. u, all held (start == next_base now)
            index = state["index"] = self._new_top_k_index(chain, per_action, state["request"][0])
            for v in range(state["next_base"], u + 1):
                slot = chain.slot_of(v)
                k_v = self.key(chain, slot)
                sym = state["symbols"].get(k_v)
                if sym is None:
                    sym = state["symbols"][k_v] = len(state["symbols"])
                action = int(chain.actions_buf[slot])
                index.add(sym, -1 if v == state["next_base"] else (action if per_action else 0))
            state.update(base=state["next_base"], carry=state["next_carry"], next_carry=np.zeros(chain.capacity, dtype=np.int64),
                         next_base=u + 1, rebuild_at=u + chain.capacity, boundary_state=index.last)
            return
        index = state["index"]
        index.add(symbol, pool)
        if u == state["next_base"] - 1:
            state["boundary_state"] = index.last
        elif u >= state["next_base"]:
            # the match of p = next_base - 1 with u: in the index up to base, then carry from before it
            p = state["next_base"] - 1
            reach = p - state["base"] + 1
            common = index.lca_length(state["boundary_state"], index.last)
            length_u = u - state["episode_start"] + 1
            if common < reach:
                m = min(common, length_u)
            elif length_u <= reach:
                m = length_u
            else:
                m = reach + int(state["carry"][u - state["next_base"]])
            state["next_carry"][u - state["next_base"]] = m

    def _aliased_enough(self, chain, threshold: float) -> bool:
        """Run the dense path and update the running mean of its candidate count; True once it exceeds ``threshold``."""
        n = self.sparse_scores(chain)[0].shape[0]
        mean = self.__dict__.get("_candidates_mean")
        if mean is None or mean[0] != chain.uid:
            mean = (chain.uid, float(n))
        else:
            mean = (chain.uid, mean[1] + (n - mean[1]) / 256.0)
        self._candidates_mean = mean
        return mean[1] > threshold

    def _start_top_k(self, chain, k: int, pool: str) -> dict:
        self._start_keys(chain)
        compiled = self._top_k_compiled()
        index = self._new_top_k_index(chain, pool == "per_action", k)
        return {"uid": chain.uid, "request": (k, pool), "t": chain.start - 1, "index": index, "symbols": {},
                "episode_start": chain.start, "level_scores": [0.0], "levels": np.zeros(1), "compiled": compiled}

    def _top_k_compiled(self) -> bool:
        compiled = _topk_kernels.AVAILABLE if self.top_k_compiled is None else bool(self.top_k_compiled)
        if compiled and not _topk_kernels.AVAILABLE:
            raise ImportError("top_k_compiled=True needs numba (pip install 'ibrl[fast]') and IBRL_NO_NUMBA unset")
        return compiled

    def _new_top_k_index(self, chain, per_action: bool, k: int):
        n_pools, cache = (chain.n_actions, k) if per_action else (1, k + 1)
        if self._top_k_compiled():
            return ArraySuffixIndex(n_pools, cache, k, per_action)
        return SuffixIndex(n_pools, cache)

    def top_k_touched(self) -> int:
        """Positions the last :meth:`top_k` query looked at (0 if none ran; for benchmarks)."""
        state = getattr(self, "_top_k_state", None)
        return 0 if state is None else state["index"].touched

    def index_size(self) -> int:
        """Number of time ids held by the hash index (for memory accounting)."""
        return sum(entry[1] for entry in getattr(self, "_index", {}).values())

    def nbytes(self) -> int:
        """Bytes of numpy state held by this metric (index buffers and scratch)."""
        index = sum(entry[0].nbytes for entry in getattr(self, "_index", {}).values())
        state = getattr(self, "_top_k_state", None)
        suffix = 0 if state is None else state["index"].nbytes() + sum(
            state[name].nbytes for name in ("carry", "next_carry", "levels") if name in state)
        return index + getattr(self, "_dense", _EMPTY_VALS).nbytes + suffix


def _run_scorer(chain, local: np.ndarray, table: np.ndarray):
    """``run_score(i, m)`` for :meth:`SuffixIndex.query_local`: the dense path's float sum along the run, oldest pair first."""
    features, cols, weights, t = chain.features_buf, local.tolist(), table.tolist(), chain.newest

    def run_score(i: int, m: int) -> float:
        acc = 0.0
        for j in range(m - 1, -1, -1):
            a, b = features[i - j].tolist(), features[t - j].tolist()
            acc = acc + weights[sum(1 for f in cols if a[f] == b[f])]
        return acc

    return run_score


def _neighbourhood(held: tuple, k: int, per_action: bool, n_actions: int) -> Neighbourhood:
    """:class:`Neighbourhood` from :meth:`SuffixIndex.query` output, in the order ``TopKSelector.select`` gives."""
    held_ids, held_scores = held
    if per_action:
        # one array per column, the actions' slices of it, each ascending (score, recency)
        flat_ids, flat_scores, bounds = [], [], [0]
        for ids, scores in zip(held_ids, held_scores):
            flat_ids += ids[::-1]
            flat_scores += scores[::-1]
            bounds.append(len(flat_ids))
        all_ids = np.array(flat_ids, dtype=np.int64)
        all_scores = np.array(flat_scores, dtype=np.float64)
        ids_out, scores_out = [], []
        for lo, hi in zip(bounds, bounds[1:]):
            ids_out.append(all_ids[lo:hi])
            scores_out.append(all_scores[lo:hi])
        return Neighbourhood(tuple(ids_out), tuple(scores_out), False)
    ids, scores = held_ids[0], held_scores[0]
    if len(ids) > k:  # more than k candidates: the selector's top k, ascending (score, recency)
        ids, scores = ids[k - 1 :: -1], scores[k - 1 :: -1]
    else:  # k or fewer: the selector keeps them all, in time order
        order = sorted(range(len(ids)), key=ids.__getitem__)
        ids, scores = [ids[j] for j in order], [scores[j] for j in order]
    ids = np.array(ids, dtype=np.int64)
    scores = np.array(scores, dtype=np.float64)
    return Neighbourhood((ids,) * n_actions, (scores,) * n_actions, True)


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

    ``cond(i, t)``: actions equal, every observation feature equal and (if
    ``match_reward``) rewards equal; ``w = 1``.  The score is the number of
    consecutive matching instances ending at ``(i, t)``.

    Parameters: ``match_reward`` (bool, default True): rewards must be equal
    too; ``include_current`` (bool, default True): the newest instance takes
    part in the match (False: the paper's literal indices, see
    :mod:`ibrl.metrics.base`).
    """

    def __init__(self, match_reward: bool = True, include_current: bool = True):
        self.match_reward = match_reward
        self.include_current = include_current

    def validate(self) -> None:
        super().validate()
        _check_flag(self, "match_reward")

    def key(self, chain, slot: int):
        if self.match_reward:
            return (int(chain.actions_buf[slot]), chain.features_buf[slot].tobytes(), float(chain.rewards_buf[slot]))
        return (int(chain.actions_buf[slot]), chain.features_buf[slot].tobytes())

    def weights(self, chain, cand_slots, slot):
        return 1.0

    def uniform_weight(self, chain) -> float:
        return 1.0

    def pair_weight(self, chain, si, st):
        return 1.0

    def pair_cond(self, chain, si, st):
        return (
            chain.actions_buf[si] == chain.actions_buf[st]
            and all(chain.features_buf[si, f] == chain.features_buf[st, f] for f in range(chain.n_features))
            and (not self.match_reward or chain.rewards_buf[si] == chain.rewards_buf[st])
        )

    def scores_are_positive(self) -> bool:
        return True


class WNNMMetric(HardMatchMetric):
    """Ribeiro & Hemerly's weighted nearest-neighbour match.

    Features split into *global* ones (coarse position, compass: must be
    equal) and *local* ones (sensor readings: counted).  ``cond(i, t)``:
    actions equal, all global features equal and (if ``match_reward``)
    rewards equal; ``w(i, t) = base_weight + local_weight * n(i, t)`` with
    ``n`` the number of equal local features.  The defaults (1.0, 0.5) give
    global similarity twice the weight of local similarity, as in the paper.

    ``global_features=None`` takes the indices the chain carries (set from
    the environment's marking); if neither says, ConfigError is raised by
    :meth:`check_chain` (which an InstanceAgent calls when it is built) or
    else when the metric first meets the chain, as it is for indices
    outside the chain's features.  ``base_weight``, ``local_weight`` must be finite and
    >= 0 (ConfigError at construction otherwise); ``match_reward`` (default
    False) adds reward equality to ``cond``; ``include_current`` as for
    :class:`NSMMetric`.
    """

    def __init__(
        self,
        global_features: Sequence[int] | None = None,
        base_weight: float = 1.0,
        local_weight: float = 0.5,
        match_reward: bool = False,
        include_current: bool = True,
    ):
        self.global_features = global_features
        self.base_weight = base_weight
        self.local_weight = local_weight
        self.match_reward = match_reward
        self.include_current = include_current

    def validate(self) -> None:
        super().validate()
        _check_flag(self, "match_reward")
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

    def check_chain(self, chain) -> None:
        """Raise now what the first step on ``chain`` would: no global features known, or indices outside it.

        :class:`~ibrl.agents.InstanceAgent` calls this when it builds its
        chain, so an agent that cannot run fails at construction.

        Raises
        ------
        ConfigError
            If ``global_features`` is None and the chain (the env's marking)
            carries none -- the message says how to pass them from Python
            and from the command line -- or an index is outside the chain's
            features.
        """
        self._global_indices(chain)

    def _global_indices(self, chain) -> list[int]:
        glob = self.global_features if self.global_features is not None else chain.global_features
        if glob is None:
            raise ConfigError(
                f"wnnm: global_features is not set and the env marks none of its {chain.n_features} features as "
                "global; pass metric={'global_features': [...]} (or global_features=[...]) to "
                "make_agent('wnnm', ...), WNNMMetric(global_features=[...]) to InstanceAgent, or "
                "metric.global_features=[...] on the command line"
            )
        glob = sorted(set(int(g) for g in glob))
        bad = [g for g in glob if not 0 <= g < chain.n_features]
        if bad:
            raise ConfigError(f"wnnm: global_features {bad} outside the chain's {chain.n_features} features "
                              f"(0..{chain.n_features - 1})")
        return glob

    def _resolve(self, chain) -> np.ndarray:
        """The global feature indices for ``chain`` (checked against it once per chain)."""
        cached = getattr(self, "_resolved", None)
        if cached is not None and cached[0] == chain.uid:
            return cached[1]
        idx = np.asarray(self._global_indices(chain), dtype=np.int64)
        self._resolved = (chain.uid, idx)
        return idx

    def start_chain(self, chain) -> None:
        self._global = self._resolve(chain)
        self._global_list = self._global.tolist()
        n = chain.n_features
        local = [f for f in range(n) if f not in set(self._global.tolist())]
        levels = chain.feature_levels
        # With few integer codes, pack each instance's local features into one-hot bits of a
        # uint64: the number of equal local features is then popcount(bits_i & bits_t).
        self._offsets = None
        if levels is not None and local and sum(levels[f] for f in local) <= 64:
            offsets, acc = [], 0
            for f in local:
                offsets.append(acc)
                acc += levels[f]
            self._offsets = offsets
            self._local = np.asarray(local, dtype=np.int64)
            self._local_list = local
            self._packed = np.zeros(chain.physical_size, dtype=np.uint64)
            self._table = self.base_weight + self.local_weight * np.arange(len(local) + 1, dtype=np.float64)
        super().start_chain(chain)

    def advance(self, chain, t: int, prev_ids: np.ndarray, prev_scores: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if self._offsets is not None:
            if self._packed.shape[0] < chain.physical_size:
                grown = np.zeros(chain.physical_size, dtype=np.uint64)
                grown[: self._packed.shape[0]] = self._packed
                self._packed = grown
            s_t = chain.slot_of(t)
            row = chain.features_buf[s_t].tolist()  # one call; Python indexing beats fancy indexing here
            self._packed[s_t] = sum(1 << (o + row[f]) for o, f in zip(self._offsets, self._local_list))
        return super().advance(chain, t, prev_ids, prev_scores)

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

    def _start_keys(self, chain) -> None:
        self._global = self._resolve(chain)
        self._global_list = self._global.tolist()

    def key(self, chain, slot: int):
        row = chain.features_buf[slot].tolist()
        g = tuple([row[f] for f in self._global_list])
        if self.match_reward:
            return (int(chain.actions_buf[slot]), g, float(chain.rewards_buf[slot]))
        return (int(chain.actions_buf[slot]), g)

    def weights(self, chain, cand_slots, slot):
        if self._offsets is not None:
            return self._table[np.bitwise_count(self._packed[cand_slots] & self._packed[slot])]
        # global features are equal within a key, so "equal local" = "equal overall" - n_global
        equal = (chain.features_buf[cand_slots] == chain.features_buf[slot]).sum(axis=1) - self._global.shape[0]
        return self.base_weight + self.local_weight * equal

    def scores_are_positive(self) -> bool:
        return self.base_weight > 0

    def pair_cond(self, chain, si, st):
        return (
            chain.actions_buf[si] == chain.actions_buf[st]
            and all(chain.features_buf[si, f] == chain.features_buf[st, f] for f in self._resolve(chain).tolist())
            and (not self.match_reward or chain.rewards_buf[si] == chain.rewards_buf[st])
        )

    def pair_weight(self, chain, si, st):
        glob = set(self._resolve(chain).tolist())
        equal = sum(
            1
            for f in range(chain.n_features)
            if f not in glob and chain.features_buf[si, f] == chain.features_buf[st, f]
        )
        return self.base_weight + self.local_weight * equal

