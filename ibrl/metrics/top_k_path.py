"""The exact top-K path of the hard-match metrics: :class:`HardMatchState`, a hard-match metric bound to a chain.

``state.top_k(k, pool)`` returns what ``TopKSelector(k, pool).select(chain,
*state.sparse_scores())`` returns without scoring every candidate: the
compiled suffix index over the chain's key symbols
(:class:`~ibrl.metrics.array_suffix_index.ArraySuffixIndex`) is walked from
the newest instance, longest match first, until every pool holds K (see
``docs/concepts.md``, "Neighbours without the score vector").  The dense
path (``advance`` + the selector) is its reference and the path a run
starts on.  The metric (a :class:`TopKPath`) supplies ``key(chain, slot)``,
``include_current`` and, to say how its weights vary,
:meth:`TopKPath.uniform_weight` or :meth:`TopKPath.local_weights`.  Both
paths' state (the dense step's scratch, the index) belong to the bound
state, never to the metric.
"""

from __future__ import annotations

import logging

import numpy as np

from ibrl.core.protocols import Neighbourhood
from ibrl.core.state_io import state_class
from ibrl.metrics.array_suffix_index import KERNELS, ArraySuffixIndex
from ibrl.metrics.base import _EMPTY_IDS, _EMPTY_VALS, HistoryState

log = logging.getLogger("ibrl")


class TopKPath:
    """What a hard-match metric tells its :class:`HardMatchState`'s top-K path: how its weights vary, and when to switch."""

    def uniform_weight(self, chain) -> float | None:
        """``w`` if every matching pair in ``chain`` has the same weight (the score is then a function of the match length), else None.

        Default None: the top-K path then asks :meth:`local_weights`.
        """
        return None

    def local_weights(self, chain) -> tuple[np.ndarray, np.ndarray] | None:
        """``(local, table)`` when ``w(i, t) = table[number of equal features among local]``, else None.

        ``local`` (int64) are feature indices, ``table`` (float64, non-decreasing)
        the weights by count.  The top-K path then scores runs exactly and
        prunes with the bound ``m * table[-1]``.  Default None.
        """
        return None

    #: The top-K path takes over once the dense path's mean number of candidates per step (a
    #: running mean over about 256 steps) exceeds this and the index's kernels are compiled (in a
    #: child process started when the mean passes an eighth of this, then loaded in a background
    #: thread: the dense path answers meanwhile, see :class:`ibrl.core.compiled.Warmup`).  0: from the first call, compiling first if need be.
    #: None (default): 512; below it the dense path holds about 50 B less per instance.
    top_k_after_candidates: float | None = None

    def top_k(self, chain, k: int, pool: str) -> Neighbourhood | None:
        """:meth:`HardMatchState.top_k` of this metric's state bound to ``chain`` (bound now if it has none)."""
        return self.bound_to(chain).top_k(k, pool)


@state_class
class HardMatchState(HistoryState):
    """A hard-match metric bound to a chain: the dense step's state and, once it took over, the top-K path's.

    Besides :class:`~ibrl.metrics.base.HistoryState`'s attributes:
    ``top`` (the top-K path's index and bookkeeping, None until it took
    over), ``top_chosen`` (the ``(k, pool)`` it took over for),
    ``candidates_mean`` (the dense path's running mean candidate count) and
    ``top_local`` (the metric's :meth:`TopKPath.local_weights` for the chain).
    Once the top-K path took over, the dense step's state is dropped
    (``scratch`` None) and :meth:`push` feeds the index instead; a later
    :meth:`sparse_scores` rebuilds it from the held window, and both are fed
    from then on.
    """

    top: dict | None = None
    top_chosen: tuple | None = None
    candidates_mean: float | None = None
    top_local: tuple | None = None
    _query_cache = None  # a hash index for queries once the dense state is dropped (never saved)

    def __getstate__(self) -> dict:
        state = super().__getstate__()
        state.pop("_query_cache", None)
        return state

    def push(self) -> None:
        """Take in the chain's next instance: the dense step (while it has its state) and the top-K index (once it took over).

        The index takes in every instance but the newest at once; the
        newest is added by the next :meth:`top_k` in the same kernel call as
        the query (one call per step).
        """
        if self.scratch is not None:
            super().push()
        else:
            self.t += 1
        top = self.top
        if top is not None:
            u, per_action = self.t, top["request"][1] == "per_action"
            if self.chain.capacity is not None:
                if "carry" in top:
                    self._evicting_add(top, u, per_action)
            elif top["t"] < u - 1:
                self._top_k_catch_up(top, per_action, u - 1)

    def sparse_scores(self) -> tuple[np.ndarray, np.ndarray]:
        if self.scratch is None:  # the top-K path took over: the dense path's state, rebuilt from the chain
            self._rebuild_dense()
        return super().sparse_scores()

    def _rebuild_dense(self) -> None:
        """The dense step's state from the held window (as a state bound now would have it), kept up from then on."""
        chain = self.chain
        self.scratch = self.metric.start_chain(chain)
        self._resolve()
        self.t = chain.start - 1
        self.cur_ids, self.cur_vals, self.prev_ids, self.prev_vals = _EMPTY_IDS, _EMPTY_VALS, _EMPTY_IDS, _EMPTY_VALS
        for _ in range(chain.start, chain.end):
            HistoryState.push(self)

    def _query_scratch(self):
        if self.scratch is not None:
            return self.scratch
        chain = self.chain
        cached = self._query_cache
        if cached is None or cached.end != chain.end:
            cached = self._query_cache = self.metric.index_scratch(chain, cached)
        return cached

    def index_size(self) -> int:
        """Number of time ids held by the dense path's hash index (0 once the top-K path took over)."""
        return 0 if self.scratch is None else self.scratch.index_size()

    def nbytes(self) -> int:
        """Bytes of numpy state: the dense path's index and scratch, the top-K path's index and tables."""
        dense = 0 if self.scratch is None else self.scratch.nbytes()
        return dense + self.top_k_nbytes()

    def _take_legacy(self, legacy: dict) -> bool:
        # a hard-match metric saved before bound states: its dense state (_index, _dense, ... and wnnm's
        # packed features) or, once the top-K path had taken over, its _top_k_state
        chain = self.chain
        top = legacy.get("_top_k_state")
        if top is not None and "weight" in top and top.get("uid") == chain.uid:
            self.top = {name: value for name, value in top.items() if name != "uid"}
        elif self._legacy_dense_current(legacy) and "_index" in legacy:
            from ibrl.metrics.hard_match import HardMatchScratch  # (hard_match imports this module)

            scratch = self.scratch = HardMatchScratch.__new__(HardMatchScratch)
            scratch.__setstate__({"index": legacy["_index"], "dense": legacy["_dense"],
                                  "since_sweep": legacy.get("_since_sweep", 0), "end": 0})
            for name in ("offsets", "local_list", "packed", "table"):
                if "_" + name in legacy:
                    setattr(scratch, name, legacy["_" + name])
        else:
            return False
        self.top_chosen = legacy.get("_top_k_chosen")
        mean, local = legacy.get("_candidates_mean"), legacy.get("_top_k_local")
        self.candidates_mean = mean[1] if mean is not None and mean[0] == chain.uid else None
        self.top_local = (local[1],) if local is not None and local[0] == chain.uid else None
        return True

    # ------------------------------------------------------------ the top-K path
    def top_k(self, k: int, pool: str) -> Neighbourhood | None:
        """The neighbourhood ``TopKSelector(k, pool).select(chain, *self.sparse_scores())`` returns, or None.

        Same ids, scores, order and tie rule (ties towards the most recent),
        computed from the compiled suffix index over the chain's key symbols
        (:class:`~ibrl.metrics.array_suffix_index.ArraySuffixIndex`) without
        scoring every candidate.  When the score is a function of the match
        length (:meth:`TopKPath.uniform_weight`) a level yields its most
        recent positions only; with weights that vary
        (:meth:`TopKPath.local_weights`, wnnm with local features) each
        level is scored exactly until the bound ``m * max weight`` of the
        next level falls below the K-th held score.

        On a chain with a ``capacity`` a held instance's score may depend
        on evicted instances (see :mod:`ibrl.metrics.base`); with a uniform
        weight the path stays exact by rebuilding the index every
        ``capacity`` steps from the held window and carrying the match
        lengths that reach back past the window's start (see
        :meth:`_top_k_evicting`).

        Declines (returns None, the caller then takes the dense path) with
        ``include_current=False``, with weights that are neither (or all
        zero), with more than 512 cache slots per index state
        (``n_pools * (k + 1)``), for varying weights (wnnm with local
        features) on a chain with a capacity (their run scores read the
        features of evicted instances), and on the reference path
        (``IBRL_NO_NUMBA=1``, see :mod:`ibrl.core.compiled`).  It also
        declines while the stream is not aliased enough to pay for the
        index: until the dense path's mean candidate count exceeds
        :attr:`TopKPath.top_k_after_candidates`, and then until the kernels
        are compiled.  Then it builds the index from the whole chain, logs
        one line, drops the dense path's state and answers from then on.
        Both paths are exact, so the switch changes no result.
        """
        top = self.top
        if top is None or top["request"] != (k, pool):
            top = self._top_k_begin(k, pool)
            if top is None:
                return None
        chain = self.chain
        per_action = pool == "per_action"
        if chain.capacity is not None:
            return self._top_k_evicting(top, k, per_action, top["weight"])
        index, local, newest = top["index"], top["local"], chain.end - 1
        # the usual step: one new instance, added and queried in one kernel call
        symbol = previous_pool = -1
        if top["t"] < newest:
            if top["t"] < newest - 1:
                self._top_k_catch_up(top, per_action, newest - 1)
            symbol, previous_pool = self._top_k_symbol(top, newest, per_action)
        episode_length = newest - top["episode_start"] + 1
        if local is None:
            ids, scores, cut, top["levels"] = index.step(symbol, previous_pool, episode_length, top["levels"],
                                                         top["weight"])
        else:
            ids, scores, cut = index.step_local(symbol, previous_pool, episode_length, chain.features_buf, *local)
        if not per_action:
            n = cut[1]
            if n < ids.shape[0]:
                ids, scores = ids[:n], scores[:n]
            return Neighbourhood.from_flat(ids, scores, cut, True, chain.n_actions)
        return Neighbourhood.from_flat(ids, scores, cut, False, chain.n_actions)

    def _top_k_begin(self, k: int, pool: str) -> dict | None:
        """The top-K state for ``(k, pool)``, built now (from the whole chain), or None to decline (see :meth:`top_k`)."""
        chain, metric = self.chain, self.metric
        per_action = pool == "per_action"
        if not metric.include_current or len(chain) == 0 or (chain.n_actions if per_action else 1) * (k + 1) > 512:
            return None
        w = metric.uniform_weight(chain)
        local = None
        if w is None:
            if self.top_local is None:
                self.top_local = (metric.local_weights(chain),)
            local = self.top_local[0]
            if local is None or not local[1][-1] > 0 or chain.capacity is not None:
                return None
        elif not w > 0:
            return None
        after = 512.0 if metric.top_k_after_candidates is None else metric.top_k_after_candidates
        chosen = self.top_chosen == (k, pool)
        if not chosen and after > 0 and not self._aliased_enough(after):
            return None
        if not (KERNELS.wait() if after <= 0 or chosen else KERNELS.usable()):
            return None  # the reference path (IBRL_NO_NUMBA), or still compiling: the dense path answers
        if not chosen:
            log.info("%s: the compiled top-K path takes over at time id %d (k=%d, pool %s)", type(metric).__name__,
                     chain.newest, k, pool)
        self.top_chosen = (k, pool)
        top = self.top = {"request": (k, pool), "t": chain.start - 1,
                          "index": self._new_top_k_index(per_action, k), "symbols": {},
                          "episode_start": chain.start, "level_scores": [0.0], "levels": np.zeros(1)}
        top["weight"], top["local"] = w, local
        # the dense path's state: a later sparse_scores() rebuilds it from the chain
        self.scratch = None
        self.cur_ids, self.cur_vals, self.prev_ids, self.prev_vals = _EMPTY_IDS, _EMPTY_VALS, _EMPTY_IDS, _EMPTY_VALS
        return top

    def _top_k_symbol(self, top: dict, u: int, per_action: bool) -> tuple[int, int]:
        """``(symbol of instance u, pool of instance u - 1)``; notes an episode start and that ``u`` is seen."""
        chain = self.chain
        slot = chain.slot_of(u)
        action = int(chain.actions_buf[slot])
        if action == -1:
            top["episode_start"] = u
        top["t"] = u
        return self._symbol(top, slot), (action if per_action else 0)

    def _symbol(self, top: dict, slot: int) -> int:
        """The small int standing for the key of the instance in ``slot`` (a key not seen yet gets the next one)."""
        key, symbols = self.metric.key(self.chain, slot), top["symbols"]
        symbol = symbols.get(key)
        if symbol is None:
            symbol = symbols[key] = len(symbols)
        return symbol

    def _top_k_catch_up(self, top: dict, per_action: bool, upto: int) -> None:
        """Add the instances since the index last took one in, up to time id ``upto``."""
        index = top["index"]
        for u in range(top["t"] + 1, upto + 1):
            index.add(*self._top_k_symbol(top, u, per_action))

    # ------------------------------------------------------- with eviction
    # The index covers the time ids base .. newest (its position q is time id base + q).  Every
    # ``capacity`` steps it is rebuilt from the held window.  A held candidate i whose match with t
    # reaches back to ``base`` has its true length (the unbounded twin's, as the dense path keeps
    # it) cut there; the rest is carry[t - i - 1] = the match of base - 1 with t - (i - base + 1),
    # a pair from before the window, measured while base - 1 was still indexed (see below).  Those
    # candidates are the owned states on the newest's suffix-link path, so a query walks it once.
    def _top_k_evicting(self, top: dict, k: int, per_action: bool, w: float) -> Neighbourhood:
        """The top-K neighbourhood on an evicting chain (uniform weight ``w``); see the comment above."""
        chain = self.chain
        if "carry" not in top:  # the window first seen is the whole history (as for a fresh dense path)
            cap = chain.capacity
            top.update(base=chain.start, carry=np.zeros(cap, dtype=np.int64), next_carry=np.zeros(cap, dtype=np.int64),
                       next_base=chain.newest + 1, rebuild_at=chain.newest + cap, boundary_state=-1)
            for u in range(top["t"] + 1, chain.end):
                self._evicting_add(top, u, per_action)
        index, base, carry, t = top["index"], top["base"], top["carry"], chain.newest
        episode_length = t - top["episode_start"] + 1
        level_scores = top["level_scores"]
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

    def _evicting_add(self, top: dict, u: int, per_action: bool) -> None:
        """Add instance ``u``: rebuild when due, else extend and measure the carry of the next window."""
        chain = self.chain
        symbol, pool = self._top_k_symbol(top, u, per_action)
        if u == top["rebuild_at"]:
            # the new window: next_base .. u, all held (start == next_base now)
            index = top["index"] = self._new_top_k_index(per_action, top["request"][0])
            for v in range(top["next_base"], u + 1):
                slot = chain.slot_of(v)
                action = int(chain.actions_buf[slot])
                index.add(self._symbol(top, slot), -1 if v == top["next_base"] else (action if per_action else 0))
            top.update(base=top["next_base"], carry=top["next_carry"], next_carry=np.zeros(chain.capacity, dtype=np.int64),
                       next_base=u + 1, rebuild_at=u + chain.capacity, boundary_state=index.last)
            return
        index = top["index"]
        index.add(symbol, pool)
        if u == top["next_base"] - 1:
            top["boundary_state"] = index.last
        elif u >= top["next_base"]:
            # the match of p = next_base - 1 with u: in the index up to base, then carry from before it
            p = top["next_base"] - 1
            reach = p - top["base"] + 1
            common = index.lca_length(top["boundary_state"], index.last)
            length_u = u - top["episode_start"] + 1
            if common < reach:
                m = min(common, length_u)
            elif length_u <= reach:
                m = length_u
            else:
                m = reach + int(top["carry"][u - top["next_base"]])
            top["next_carry"][u - top["next_base"]] = m

    def _aliased_enough(self, threshold: float) -> bool:
        """Update the running mean of the dense path's candidate count; True once it exceeds ``threshold``."""
        n = self.sparse_scores()[0].shape[0]
        mean = self.candidates_mean
        mean = self.candidates_mean = float(n) if mean is None else mean + (n - mean) / 256.0
        if mean > threshold / 8:
            KERNELS.prefetch()  # the switch may come: have the index compiled (in a child process) by then
        return mean > threshold

    def _new_top_k_index(self, per_action: bool, k: int) -> ArraySuffixIndex:
        n_pools, cache = (self.chain.n_actions, k) if per_action else (1, k + 1)
        return ArraySuffixIndex(n_pools, cache, k, per_action)

    def top_k_touched(self) -> int:
        """Positions the last :meth:`top_k` query looked at (0 if none ran; for benchmarks)."""
        return 0 if self.top is None else self.top["index"].touched

    def top_k_nbytes(self) -> int:
        """Bytes of the top-K path's index and tables (0 before it is built)."""
        top = self.top
        return 0 if top is None else top["index"].nbytes() + sum(
            top[name].nbytes for name in ("carry", "next_carry", "levels") if name in top)


def _neighbourhood(held: tuple, k: int, per_action: bool, n_actions: int) -> Neighbourhood:
    """:class:`Neighbourhood` from :meth:`ArraySuffixIndex.query` output, in the order ``TopKSelector.select`` gives."""
    held_ids, held_scores = held
    if per_action:
        # one array per column, the actions' slices of it, each ascending (score, recency)
        flat_ids, flat_scores, bounds = [], [], [0]
        for ids, scores in zip(held_ids, held_scores):
            flat_ids += ids[::-1]
            flat_scores += scores[::-1]
            bounds.append(len(flat_ids))
        return Neighbourhood.from_flat(np.array(flat_ids, dtype=np.int64), np.array(flat_scores, dtype=np.float64),
                                       bounds, False, n_actions)
    ids, scores = held_ids[0], held_scores[0]
    if len(ids) > k:  # more than k candidates: the selector's top k, ascending (score, recency)
        ids, scores = ids[k - 1 :: -1], scores[k - 1 :: -1]
    else:  # k or fewer: the selector keeps them all, in time order
        order = sorted(range(len(ids)), key=ids.__getitem__)
        ids, scores = [ids[j] for j in order], [scores[j] for j in order]
    ids = np.array(ids, dtype=np.int64)
    scores = np.array(scores, dtype=np.float64)
    return Neighbourhood((ids,) * n_actions, (scores,) * n_actions, True)
