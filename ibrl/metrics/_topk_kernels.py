"""Compiled (numba) twin of :class:`ibrl.metrics.suffix_index.SuffixIndex`: the same automaton in numpy arrays.

:class:`ArraySuffixIndex` keeps the suffix automaton, the child lists and
the per-pool recency caches of :mod:`ibrl.metrics.suffix_index` (read its
docstring for the algorithm) in a few numpy arrays, and runs
:meth:`~ArraySuffixIndex.add` and the queries as numba kernels.  Its
answers are the pure-Python index's, position for position (the automaton
is canonical; caches and queries follow the same rules); the tests run both
against the brute-force reference.

numba is optional (the ``fast`` extra).  :data:`AVAILABLE` is False when it
is not installed or ``IBRL_NO_NUMBA=1`` is set; :func:`make_index` then
returns the pure-Python :class:`~ibrl.metrics.suffix_index.SuffixIndex`.

Layout (all int32 unless said): ``st[x]`` = one row per state, columns
:data:`LEN` .. :data:`CLONE`; ``ed[e]`` = one row per extra transition
(symbol, target, next edge); ``root[symbol]`` = the root's transitions;
``caches`` = the big states' blocks (per pool: an insert counter, then a
ring of ``cache`` positions); ``pools[i]`` (uint8/int32) = 1 + the pool of
position ``i`` (0: none); ``meta`` (int64) = counters.  All plain numpy, so
the index pickles and saves as it is.
"""

from __future__ import annotations

import os

import numpy as np

try:  # optional: the ``fast`` extra
    if os.environ.get("IBRL_NO_NUMBA", "") not in ("", "0"):
        raise ImportError("IBRL_NO_NUMBA is set")
    import numba

    AVAILABLE = True
except ImportError:  # pragma: no cover - depends on the environment
    numba = None
    AVAILABLE = False

# columns of ``st``
LEN, LINK, FSYM, FTGT, EHEAD, FCHILD, NSIB, BLOCK, CLONE = range(9)
N_COLS = 9
# columns of ``ed``
ESYM, ETGT, ENEXT = range(3)
# entries of ``meta``
M_STATES, M_EDGES, M_CACHES, M_LAST, M_SIZE, M_TOUCHED, M_POOLS, M_CACHE, M_BLOCK, M_K, M_PER_ACTION = range(11)
N_META = 11


def _jit(fn):
    return numba.njit(cache=True, nogil=True)(fn) if AVAILABLE else fn


# ------------------------------------------------------------------ growth
# Kernels never allocate the index's arrays (returning new arrays to Python costs more than the
# work of a step): :func:`_room` checks, read-only, that one add fits, and the caller grows first.
@_jit
def _room(st, ed, root, caches, meta, symbol, cache, block_size):
    """0 if :func:`_add` with ``symbol`` fits in the arrays as they are (an upper bound of what it
    writes), else the array to grow first: 1 ``st``, 2 ``ed``, 3 ``caches``."""
    if meta[M_STATES] + 2 > st.shape[0]:
        return 1
    edges = 0
    p = meta[M_LAST]
    while p != -1:
        q = _target(st, ed, root, p, symbol)
        if q != -1:
            if st[q, FTGT] != -1:  # a clone copies q's transitions
                edges += 1
                e = st[q, EHEAD]
                while e != -1:
                    edges += 1
                    e = ed[e, ENEXT]
            break
        edges += 1
        p = st[p, LINK]
    if meta[M_EDGES] + edges > ed.shape[0]:
        return 2
    blocks = 1  # a clone's copy
    x = meta[M_LAST]
    while x > 0:
        if st[x, BLOCK] <= -cache:
            blocks += 1
        x = st[x, LINK]
    return 0 if meta[M_CACHES] + blocks * block_size <= caches.shape[0] else 3


# --------------------------------------------------------------- automaton
@_jit
def _new_state(st, meta, length, clone):
    x = meta[M_STATES]
    st[x, LEN] = length
    st[x, LINK] = -1
    st[x, FSYM] = 0
    st[x, FTGT] = -1
    st[x, EHEAD] = -1
    st[x, FCHILD] = -1
    st[x, NSIB] = -1
    st[x, BLOCK] = -1
    st[x, CLONE] = clone
    meta[M_STATES] = x + 1
    return x


@_jit
def _target(st, ed, root, state, symbol):
    if state == 0:
        return root[symbol]
    t = st[state, FTGT]
    if t == -1 or st[state, FSYM] == symbol:
        return t
    e = st[state, EHEAD]
    while e != -1 and ed[e, ESYM] != symbol:
        e = ed[e, ENEXT]
    return -1 if e == -1 else ed[e, ETGT]


@_jit
def _retarget(st, ed, root, state, symbol, target):
    if state == 0:
        root[symbol] = target
        return
    if st[state, FSYM] == symbol and st[state, FTGT] != -1:
        st[state, FTGT] = target
        return
    e = st[state, EHEAD]
    while ed[e, ESYM] != symbol:
        e = ed[e, ENEXT]
    ed[e, ETGT] = target


@_jit
def _add_edge(st, ed, root, meta, state, symbol, target):
    if state == 0:
        root[symbol] = target
        return
    if st[state, FTGT] == -1:
        st[state, FSYM] = symbol
        st[state, FTGT] = target
        return
    e = meta[M_EDGES]
    ed[e, ESYM] = symbol
    ed[e, ETGT] = target
    ed[e, ENEXT] = st[state, EHEAD]
    st[state, EHEAD] = e
    meta[M_EDGES] = e + 1


@_jit
def _attach(st, child, parent):
    st[child, LINK] = parent
    if parent:
        st[child, NSIB] = st[parent, FCHILD]
        st[parent, FCHILD] = child


@_jit
def _detach(st, child):
    parent = st[child, LINK]
    if not parent:
        return
    c = st[parent, FCHILD]
    if c == child:
        st[parent, FCHILD] = st[child, NSIB]
        return
    while st[c, NSIB] != child:
        c = st[c, NSIB]
    st[c, NSIB] = st[child, NSIB]


@_jit
def _extend(st, ed, root, caches, meta, symbol, block_size):
    last = meta[M_LAST]
    cur = _new_state(st, meta, st[last, LEN] + 1, 0)
    p = last
    q = -1
    while p != -1:
        q = _target(st, ed, root, p, symbol)
        if q != -1:
            break
        _add_edge(st, ed, root, meta, p, symbol, cur)
        p = st[p, LINK]
    if p == -1:
        _attach(st, cur, 0)
    elif st[p, LEN] + 1 == st[q, LEN]:
        _attach(st, cur, q)
    else:
        clone = _new_state(st, meta, st[p, LEN] + 1, 1)
        if st[q, FTGT] != -1:
            _add_edge(st, ed, root, meta, clone, st[q, FSYM], st[q, FTGT])
            e = st[q, EHEAD]
            while e != -1:
                _add_edge(st, ed, root, meta, clone, ed[e, ESYM], ed[e, ETGT])
                e = ed[e, ENEXT]
        b = st[q, BLOCK]
        if b >= 0:  # the clone's subtree is q's plus cur's (cur holds nothing registered yet)
            nb = meta[M_CACHES]
            caches[nb : nb + block_size] = caches[b : b + block_size]
            meta[M_CACHES] = nb + block_size
            st[clone, BLOCK] = nb
        else:
            st[clone, BLOCK] = b
        parent = st[q, LINK]
        _detach(st, q)
        _attach(st, clone, parent)
        _attach(st, q, clone)
        _attach(st, cur, clone)
        while p != -1 and _target(st, ed, root, p, symbol) == q:
            _retarget(st, ed, root, p, symbol, clone)
            p = st[p, LINK]
    meta[M_LAST] = cur


# --------------------------------------------------------------- positions
@_jit
def _positions(st, state, skip, below):
    """Positions ``< below`` in the subtree of ``state`` minus the subtree of ``skip`` (any order)."""
    out = [np.int64(0) for _ in range(0)]
    stack = [np.int64(state)]
    while len(stack):
        x = stack.pop()
        if st[x, CLONE] == 0 and st[x, LEN] <= below:
            out.append(np.int64(st[x, LEN] - 1))
        c = st[x, FCHILD]
        while c != -1:
            if c != skip:
                stack.append(np.int64(c))
            c = st[c, NSIB]
    return out


@_jit
def _make_big(st, caches, pools, meta, state, cache, block_size):
    b = meta[M_CACHES]
    caches[b : b + block_size] = 0
    meta[M_CACHES] = b + block_size
    st[state, BLOCK] = b
    found = _positions(st, state, -1, meta[M_SIZE])
    found.sort()
    width = cache + 1
    for i in found:
        p = np.int64(pools[i]) - 1
        if p >= 0:
            base = b + p * width
            n = caches[base]
            caches[base + 1 + n % cache] = i
            caches[base] = n + 1


@_jit
def _add(st, ed, root, caches, pools, meta, symbol, previous_pool, cache, block_size):
    """Register the previous position in ``previous_pool`` (-1: none), then extend by ``symbol``.

    Returns 0, or (having changed nothing) the array that lacks room (see :func:`_room`).
    """
    short = _room(st, ed, root, caches, meta, symbol, cache, block_size)
    if short:
        return short
    size = meta[M_SIZE]
    if size:
        i = size - 1
        pools[i] = previous_pool + 1
        width = cache + 1
        x = meta[M_LAST]
        while x > 0:
            b = st[x, BLOCK]
            if b >= 0:
                if previous_pool >= 0:
                    base = b + previous_pool * width
                    n = caches[base]
                    caches[base + 1 + n % cache] = i
                    caches[base] = n + 1
            elif b <= -cache:
                _make_big(st, caches, pools, meta, x, cache, block_size)
            else:
                st[x, BLOCK] = b - 1
            x = st[x, LINK]
    _extend(st, ed, root, caches, meta, symbol, block_size)
    meta[M_SIZE] = size + 1
    return 0


# ------------------------------------------------------------------- query
@_jit
def _query(st, caches, pools, meta, episode_length, n_pools, cache, out_ids, out_m, out_n, floor):
    """Per pool the ``cache`` best positions >= ``floor`` and their match lengths, best first (see SuffixIndex.query)."""
    width = cache + 1
    last = meta[M_LAST]
    newest = meta[M_SIZE] - 1
    is_open = np.ones(n_pools, dtype=np.bool_)
    n_open = n_pools
    out_n[:] = 0
    touched = 0
    v = last
    while st[st[v, LINK], LEN] >= episode_length:
        v = st[v, LINK]
    m = episode_length
    prev = -1
    while v > 0 and n_open > 0:
        b = st[v, BLOCK]
        if b >= 0:
            for p in range(n_pools):
                if not is_open[p]:
                    continue
                base = b + p * width
                n = caches[base]
                have = out_n[p]
                if n == have:
                    continue
                count = cache if n >= cache else n
                touched += count
                h = n % cache
                got = have
                for r in range(count):
                    slot = h - 1 - r if r < h else cache - 1 - (r - h)
                    if n < cache:
                        slot = n - 1 - r
                    i = caches[base + 1 + slot]
                    if i < floor:
                        break  # the ring is newest first: the rest are evicted too
                    if have:
                        dup = False
                        for j in range(have):
                            if out_ids[p, j] == i:
                                dup = True
                                break
                        if dup:
                            continue
                    if got < cache:
                        out_ids[p, got] = i
                        out_m[p, got] = m
                        got += 1
                out_n[p] = got
                if got == cache:
                    is_open[p] = False
                    n_open -= 1
        elif v != last or st[v, FCHILD] != -1:
            found = _positions(st, v, prev, newest)
            touched += len(found)
            found.sort()
            for r in range(len(found) - 1, -1, -1):
                i = found[r]
                p = np.int64(pools[i]) - 1
                if p >= 0 and out_n[p] < cache and i >= floor:
                    out_ids[p, out_n[p]] = i
                    out_m[p, out_n[p]] = m
                    out_n[p] += 1
                    if out_n[p] == cache:
                        is_open[p] = False
                        n_open -= 1
        prev = v
        v = st[v, LINK]
        m = st[v, LEN]
    meta[M_TOUCHED] = touched


@_jit
def _lca_length(st, x, y):
    """Length of the lowest common ancestor of states ``x`` and ``y`` (see SuffixIndex.lca_length)."""
    while x != y:
        if st[x, LEN] > st[y, LEN]:
            x = st[x, LINK]
        else:
            y = st[y, LINK]
    return st[x, LEN]


@_jit
def _path_positions(st, meta):
    """Positions of the owned states above the newest's, longest first (see SuffixIndex.path_positions)."""
    n = 0
    v = st[meta[M_LAST], LINK]
    while v > 0:
        n += st[v, CLONE] == 0
        v = st[v, LINK]
    out = np.empty(n, dtype=np.int64)
    n = 0
    v = st[meta[M_LAST], LINK]
    while v > 0:
        if st[v, CLONE] == 0:
            out[n] = st[v, LEN] - 1
            n += 1
        v = st[v, LINK]
    return out


@_jit
def _run_score(features, local, table, i, t, m):
    """WNNM's score of a run of ``m`` matching pairs ending at ``(i, t)``: the dense path's float sum, oldest pair first."""
    acc = 0.0
    for j in range(m - 1, -1, -1):
        equal = 0
        for f in local:
            if features[i - j, f] == features[t - j, f]:
                equal += 1
        acc = acc + table[equal]
    return acc


@_jit
def _query_local(st, pools, meta, episode_length, n_pools, cache, features, local, table, out_ids, out_s, out_n):
    """Per pool the ``cache`` best positions by WNNM score (weights vary along a run), best first.

    Walks the levels deepest first and scores every position of a level
    exactly, until each pool holds ``cache`` and the level's bound falls
    below its worst held score.  The bound of level ``m`` is ``m * wmax``
    (``wmax = table[-1]``, the largest weight) raised by a relative
    ``4 m 2**-53``, more than the rounding of any float sum of ``m`` weights
    <= ``wmax``: no run of length <= ``m`` scores above it.  Zero scores
    are no candidates (the dense path drops them).
    """
    wmax = table[table.shape[0] - 1]
    last = meta[M_LAST]
    newest = meta[M_SIZE] - 1
    out_n[:] = 0
    closed = np.zeros(n_pools, dtype=np.bool_)
    n_open = n_pools
    touched = 0
    v = last
    while st[st[v, LINK], LEN] >= episode_length:
        v = st[v, LINK]
    m = episode_length
    prev = -1
    while v > 0 and n_open > 0:
        bound = m * wmax * (1.0 + 4.0 * m * 2.0**-53)
        for p in range(n_pools):
            if not closed[p] and out_n[p] == cache and bound < out_s[p, cache - 1]:
                closed[p] = True
                n_open -= 1
        if n_open == 0:
            break
        if v != last or st[v, FCHILD] != -1:
            found = _positions(st, v, prev, newest)
            touched += len(found)
            for i in found:
                p = np.int64(pools[i]) - 1
                if p < 0 or closed[p]:
                    continue
                s = _run_score(features, local, table, i, newest, m)
                if s <= 0.0:
                    continue
                n = out_n[p]
                # insert (s, i) into pool p's list, ordered by descending (score, position)
                if n == cache and (s < out_s[p, n - 1] or (s == out_s[p, n - 1] and i < out_ids[p, n - 1])):
                    continue
                j = n if n < cache else cache - 1
                while j > 0 and (out_s[p, j - 1] < s or (out_s[p, j - 1] == s and out_ids[p, j - 1] < i)):
                    out_s[p, j] = out_s[p, j - 1]
                    out_ids[p, j] = out_ids[p, j - 1]
                    j -= 1
                out_s[p, j] = s
                out_ids[p, j] = i
                if n < cache:
                    out_n[p] = n + 1
        prev = v
        v = st[v, LINK]
        m = st[v, LEN]
    meta[M_TOUCHED] = touched


@_jit
def _order(out_ids, out_n, per_action, k, pick_pool, pick_rank, bounds):
    """Where each held entry goes in ``TopKSelector.select``'s order; returns the number of entries.

    Entry ``r`` of the output is held entry ``(pick_pool[r], pick_rank[r])``;
    ``bounds[p] .. bounds[p + 1]`` is pool ``p``'s stretch, ascending
    (score, recency).  A global pool (``per_action`` False) with more than
    ``k`` held keeps its best ``k``; with ``k`` or fewer it keeps them all,
    in time order.
    """
    n_pools = out_n.shape[0]
    bounds[0] = 0
    if per_action:
        at = 0
        for p in range(n_pools):
            n = out_n[p]
            for r in range(n):
                pick_pool[at + r] = p
                pick_rank[at + r] = n - 1 - r
            at += n
            bounds[p + 1] = at
        return at
    n = out_n[0]
    if n > k:
        for r in range(k):
            pick_pool[r] = 0
            pick_rank[r] = k - 1 - r
        n = k
    else:
        order = np.argsort(out_ids[0, :n])
        for r in range(n):
            pick_pool[r] = 0
            pick_rank[r] = order[r]
    bounds[1] = n
    return n


@_jit
def _emit_levels(out_ids, out_m, out_n, per_action, k, levels, ids, vals, bounds, pick_pool, pick_rank):
    """Fill ``ids``, ``vals`` (``levels[match length]``) and ``bounds``; returns -1, or the longest
    match held when ``levels`` is too short for it (nothing usable written then)."""
    n = _order(out_ids, out_n, per_action, k, pick_pool, pick_rank, bounds)
    longest = -1
    for r in range(n):
        m = out_m[pick_pool[r], pick_rank[r]]
        if m >= levels.shape[0] and m > longest:
            longest = m
    if longest >= 0:
        return longest
    for r in range(n):
        p, j = pick_pool[r], pick_rank[r]
        ids[r] = out_ids[p, j]
        vals[r] = levels[out_m[p, j]]
    return -1


@_jit
def _emit_scores(out_ids, out_s, out_n, per_action, k, ids, vals, bounds, pick_pool, pick_rank):
    n = _order(out_ids, out_n, per_action, k, pick_pool, pick_rank, bounds)
    for r in range(n):
        p, j = pick_pool[r], pick_rank[r]
        ids[r] = out_ids[p, j]
        vals[r] = out_s[p, j]


# The scratch matrix ``sc`` (int64, persistent): row 0 held ids (pool p's at p*cache ..), row 1 their
# match lengths, rows 2-3 the output order (pool, rank), row 4 the count held per pool, row 5 the
# output bounds.  One argument instead of six: a call costs per argument.
R_IDS, R_LEN, R_PICK_POOL, R_PICK_RANK, R_COUNT, R_BOUNDS = range(6)


@_jit
def _step(st, ed, root, caches, pools, meta, sc, levels, ids, vals, symbol, previous_pool, episode_length):
    """Add ``symbol`` (none if < 0), query the newest position and write the output: one call per agent step.

    Returns -1 - (the array to grow) when the arrays lack room (nothing changed: grow, call again),
    -1 when ``ids``/``vals``/``sc[R_BOUNDS]`` hold the answer, or the longest
    held match when ``levels`` is too short for it (the query is in ``sc``:
    extend ``levels`` and call :func:`_emit`).
    """
    n_pools, cache = meta[M_POOLS], meta[M_CACHE]
    if symbol >= 0:
        short = _add(st, ed, root, caches, pools, meta, symbol, previous_pool, cache, meta[M_BLOCK])
        if short:
            return -1 - short
    w = n_pools * cache
    out_ids = sc[R_IDS, :w].reshape((n_pools, cache))
    out_m = sc[R_LEN, :w].reshape((n_pools, cache))
    _query(st, caches, pools, meta, episode_length, n_pools, cache, out_ids, out_m, sc[R_COUNT, :n_pools], 0)
    return _emit(meta, sc, levels, ids, vals)


@_jit
def _emit(meta, sc, levels, ids, vals):
    n_pools, cache = meta[M_POOLS], meta[M_CACHE]
    w = n_pools * cache
    out_ids = sc[R_IDS, :w].reshape((n_pools, cache))
    return _emit_levels(out_ids, sc[R_LEN, :w].reshape((n_pools, cache)), sc[R_COUNT, :n_pools], meta[M_PER_ACTION] != 0,
                        meta[M_K], levels, ids, vals, sc[R_BOUNDS], sc[R_PICK_POOL], sc[R_PICK_RANK])


@_jit
def _step_local(st, ed, root, caches, pools, meta, sc, out_s, ids, vals, symbol, previous_pool, episode_length,
                features, local, table):
    """:func:`_step` for WNNM's varying weights (scores in ``out_s``, see :func:`_query_local`); returns < -1 or -1."""
    n_pools, cache = meta[M_POOLS], meta[M_CACHE]
    if symbol >= 0:
        short = _add(st, ed, root, caches, pools, meta, symbol, previous_pool, cache, meta[M_BLOCK])
        if short:
            return -1 - short
    w = n_pools * cache
    out_ids = sc[R_IDS, :w].reshape((n_pools, cache))
    out_n = sc[R_COUNT, :n_pools]
    _query_local(st, pools, meta, episode_length, n_pools, cache, features, local, table, out_ids, out_s, out_n)
    _emit_scores(out_ids, out_s, out_n, meta[M_PER_ACTION] != 0, meta[M_K], ids, vals, sc[R_BOUNDS],
                 sc[R_PICK_POOL], sc[R_PICK_RANK])
    return -1


# ------------------------------------------------------------------- class
class ArraySuffixIndex:
    """:class:`~ibrl.metrics.suffix_index.SuffixIndex` in numpy arrays with numba kernels (same answers).

    Built for one request: ``n_pools`` pools (``n_actions`` per action, or
    1), ``cache`` neighbours kept per pool, and the selector's ``k`` and
    pool kind for the output order.  :meth:`add` appends a position;
    :meth:`step` (optionally) appends one and answers the query, in the
    layout ``TopKSelector.select`` returns.
    """

    def __init__(self, n_pools: int, cache: int, k: int, per_action: bool):
        self.n_pools = n_pools
        self.cache = cache
        self.block_size = n_pools * (cache + 1)
        self.st = np.empty((1024, N_COLS), dtype=np.int32)
        self.st[0] = (0, -1, 0, -1, -1, -1, -1, -1, 1)  # the root owns no position
        self.ed = np.empty((1024, 3), dtype=np.int32)
        self.root = np.full(16, -1, dtype=np.int32)
        self.caches = np.zeros(1024, dtype=np.int32)
        self.pools = np.zeros(1024, dtype=np.uint8 if n_pools < 255 else np.int32)
        self.meta = np.zeros(N_META, dtype=np.int64)
        self.meta[M_STATES] = 1
        self.meta[M_POOLS], self.meta[M_CACHE], self.meta[M_BLOCK] = n_pools, cache, self.block_size
        self.meta[M_K], self.meta[M_PER_ACTION] = k, int(per_action)
        self.sc = np.zeros((6, max(n_pools * cache, n_pools + 1)), dtype=np.int64)
        self.out_s = np.zeros((n_pools, cache), dtype=np.float64)

    @property
    def size(self) -> int:
        return int(self.meta[M_SIZE])

    @property
    def touched(self) -> int:
        """Positions the last query looked at."""
        return int(self.meta[M_TOUCHED])

    def _prepare(self, symbol: int) -> None:
        """Room in the arrays the Python side grows (the root column, the pools)."""
        if symbol >= self.root.shape[0]:
            grown = np.full(max(symbol + 1, 2 * self.root.shape[0]), -1, dtype=np.int32)
            grown[: self.root.shape[0]] = self.root
            self.root = grown
        if self.meta[M_SIZE] >= self.pools.shape[0]:
            self.pools = _grown(self.pools, self.pools.shape[0] + 1)

    def add(self, symbol: int, previous_pool: int) -> None:
        """Append the next position with ``symbol`` (int >= 0); the previous one votes in ``previous_pool`` (-1: none)."""
        self._prepare(symbol)
        while short := _add(self.st, self.ed, self.root, self.caches, self.pools, self.meta, symbol, previous_pool,
                            self.cache, self.block_size):
            self._make_room(short)

    def _make_room(self, short: int) -> None:
        """Grow the array :func:`_room` named (1 ``st``, 2 ``ed``, 3 ``caches``) by an eighth."""
        meta = self.meta
        if short == 1:
            self.st = _grown(self.st, int(meta[M_STATES]) + 2)
        elif short == 2:
            self.ed = _grown(self.ed, int(meta[M_EDGES]) + 64)  # again if one add needs more
        else:
            self.caches = _grown(self.caches, int(meta[M_CACHES]) + 64 * self.block_size)

    def step(self, symbol: int, previous_pool: int, episode_length: int, levels: np.ndarray, weight: float):
        """Append ``symbol`` (-1: nothing new), then ``(ids, scores, bounds, levels)`` for the newest position.

        The score of match length ``m`` is ``levels[m]``; ``levels`` is
        extended (running float sums of ``weight``) when a longer match is
        held, and the returned one replaces it.  ``ids[bounds[p]:bounds[p +
        1]]`` are pool ``p``'s neighbours, ascending (score, recency); a
        global pool's are ``ids[:bounds[1]]`` (see :func:`_order`).
        ``bounds`` is a list.
        """
        if symbol >= 0:
            self._prepare(symbol)
        total = self.n_pools * self.cache
        ids, vals = np.empty(total, dtype=np.int64), np.empty(total, dtype=np.float64)
        r = _step(self.st, self.ed, self.root, self.caches, self.pools, self.meta, self.sc, levels, ids, vals,
                  symbol, previous_pool, episode_length)
        while r < -1:
            self._make_room(-1 - r)
            r = _step(self.st, self.ed, self.root, self.caches, self.pools, self.meta, self.sc, levels, ids, vals,
                      symbol, previous_pool, episode_length)
        if r >= 0:
            levels = extend_levels(levels, r, weight)
            _emit(self.meta, self.sc, levels, ids, vals)
        return ids, vals, self.sc[R_BOUNDS, : self.n_pools + 1].tolist(), levels

    def step_local(self, symbol: int, previous_pool: int, episode_length: int, features, local, table):
        """:meth:`step` with WNNM's varying weights: ``(ids, scores, bounds)`` (``features`` indexed by time id)."""
        if symbol >= 0:
            self._prepare(symbol)
        total = self.n_pools * self.cache
        ids, vals = np.empty(total, dtype=np.int64), np.empty(total, dtype=np.float64)
        while (r := _step_local(self.st, self.ed, self.root, self.caches, self.pools, self.meta, self.sc, self.out_s,
                                ids, vals, symbol, previous_pool, episode_length, features, local, table)) < -1:
            self._make_room(-1 - r)
        return ids, vals, self.sc[R_BOUNDS, : self.n_pools + 1].tolist()

    # the primitives the evicting path (HardMatchMetric with a capacity) builds on, as SuffixIndex's
    @property
    def last(self) -> int:
        """The state of the newest position."""
        return int(self.meta[M_LAST])

    def lca_length(self, x: int, y: int) -> int:
        return int(_lca_length(self.st, x, y))

    def path_positions(self) -> list:
        return _path_positions(self.st, self.meta).tolist()

    def query(self, episode_length: int, level_scores: list, weight: float, floor: int = 0) -> tuple[list, list]:
        """:meth:`SuffixIndex.query`'s answer (lists, best first), from the compiled query."""
        out_ids = self.sc[R_IDS, : self.n_pools * self.cache].reshape((self.n_pools, self.cache))
        out_m = self.sc[R_LEN, : self.n_pools * self.cache].reshape((self.n_pools, self.cache))
        count = self.sc[R_COUNT, : self.n_pools]
        _query(self.st, self.caches, self.pools, self.meta, episode_length, self.n_pools, self.cache, out_ids, out_m,
               count, floor)
        held_ids, held_scores = [], []
        for p, n in enumerate(count.tolist()):
            lengths = out_m[p, :n].tolist()
            while lengths and len(level_scores) <= max(lengths):
                level_scores.append(level_scores[-1] + weight)
            held_ids.append(out_ids[p, :n].tolist())
            held_scores.append([level_scores[m] for m in lengths])
        return held_ids, held_scores

    def nbytes(self) -> int:
        """Bytes of the index's arrays (allocated)."""
        return sum(a.nbytes for a in (self.st, self.ed, self.root, self.caches, self.pools, self.meta, self.sc,
                                      self.out_s))


def _grown(a: np.ndarray, need: int) -> np.ndarray:
    """A copy of ``a`` with at least ``need`` rows, about an eighth more than it had (zeros after)."""
    n = a.shape[0]
    grown = np.zeros((max(need, n + n // 8 + 64),) + a.shape[1:], dtype=a.dtype)
    grown[:n] = a
    return grown


def extend_levels(levels: np.ndarray, need: int, w: float) -> np.ndarray:
    """``levels`` (``levels[m]`` = the float sum of ``m`` weights ``w``, added one at a time as the dense path does) up to ``need``."""
    grown = np.empty(max(need + 1, 2 * levels.shape[0]), dtype=np.float64)
    grown[: levels.shape[0]] = levels
    acc = float(levels[-1])
    for m in range(levels.shape[0], grown.shape[0]):
        acc = acc + w
        grown[m] = acc
    return grown
