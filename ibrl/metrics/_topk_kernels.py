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
M_STATES, M_EDGES, M_CACHES, M_LAST, M_SIZE, M_TOUCHED = range(6)


def _jit(fn):
    return numba.njit(cache=True, nogil=True)(fn) if AVAILABLE else fn


# ------------------------------------------------------------------ growth
@_jit
def _rows(a, need):
    """``a`` with at least ``need`` rows (grown by a quarter: allocated bytes stay close to used ones)."""
    n = a.shape[0]
    if need <= n:
        return a
    grown = np.empty((max(need, n + n // 4 + 64), a.shape[1]), dtype=a.dtype)
    grown[:n] = a
    return grown


@_jit
def _cells(a, need):
    n = a.shape[0]
    if need <= n:
        return a
    grown = np.zeros(max(need, n + n // 4 + 256), dtype=a.dtype)
    grown[:n] = a
    return grown


# --------------------------------------------------------------- automaton
@_jit
def _new_state(st, meta, length, clone):
    x = meta[M_STATES]
    st = _rows(st, x + 1)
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
    return st, x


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
        return ed
    if st[state, FTGT] == -1:
        st[state, FSYM] = symbol
        st[state, FTGT] = target
        return ed
    e = meta[M_EDGES]
    ed = _rows(ed, e + 1)
    ed[e, ESYM] = symbol
    ed[e, ETGT] = target
    ed[e, ENEXT] = st[state, EHEAD]
    st[state, EHEAD] = e
    meta[M_EDGES] = e + 1
    return ed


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
    st, cur = _new_state(st, meta, st[last, LEN] + 1, 0)
    p = last
    q = -1
    while p != -1:
        q = _target(st, ed, root, p, symbol)
        if q != -1:
            break
        ed = _add_edge(st, ed, root, meta, p, symbol, cur)
        p = st[p, LINK]
    if p == -1:
        _attach(st, cur, 0)
    elif st[p, LEN] + 1 == st[q, LEN]:
        _attach(st, cur, q)
    else:
        st, clone = _new_state(st, meta, st[p, LEN] + 1, 1)
        if st[q, FTGT] != -1:
            ed = _add_edge(st, ed, root, meta, clone, st[q, FSYM], st[q, FTGT])
            e = st[q, EHEAD]
            while e != -1:
                ed = _add_edge(st, ed, root, meta, clone, ed[e, ESYM], ed[e, ETGT])
                e = ed[e, ENEXT]
        b = st[q, BLOCK]
        if b >= 0:  # the clone's subtree is q's plus cur's (cur holds nothing registered yet)
            nb = meta[M_CACHES]
            caches = _cells(caches, nb + block_size)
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
    return st, ed, caches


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
    caches = _cells(caches, b + block_size)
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
    return caches


@_jit
def _add(st, ed, root, caches, pools, meta, symbol, previous_pool, cache, block_size):
    """Register the previous position in ``previous_pool`` (-1: none), then extend by ``symbol``."""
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
                caches = _make_big(st, caches, pools, meta, x, cache, block_size)
            else:
                st[x, BLOCK] = b - 1
            x = st[x, LINK]
    st, ed, caches = _extend(st, ed, root, caches, meta, symbol, block_size)
    meta[M_SIZE] = size + 1
    return st, ed, caches


# ------------------------------------------------------------------- query
@_jit
def _query(st, caches, pools, meta, episode_length, n_pools, cache, out_ids, out_m, out_n):
    """Per pool the ``cache`` best positions and their match lengths, best first (see SuffixIndex.query)."""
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
                if p >= 0 and out_n[p] < cache:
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
def _flatten(out_ids, out_vals, out_n, per_action, k):
    """The held lists in ``TopKSelector.select``'s order: ``(ids, vals, bounds)``, per pool ascending (score, recency).

    A global pool (``per_action`` False) with more than ``k`` held keeps
    its best ``k``; with ``k`` or fewer it keeps them all, in time order.
    """
    n_pools = out_n.shape[0]
    total = 0
    for p in range(n_pools):
        total += out_n[p]
    if not per_action:
        total = min(total, k)
    ids = np.empty(total, dtype=np.int64)
    vals = np.empty(total, dtype=out_vals.dtype)
    bounds = np.zeros(n_pools + 1, dtype=np.int64)
    if per_action:
        at = 0
        for p in range(n_pools):
            n = out_n[p]
            for r in range(n):
                ids[at + r] = out_ids[p, n - 1 - r]
                vals[at + r] = out_vals[p, n - 1 - r]
            at += n
            bounds[p + 1] = at
        return ids, vals, bounds
    n = out_n[0]
    if n > k:
        for r in range(k):
            ids[r] = out_ids[0, k - 1 - r]
            vals[r] = out_vals[0, k - 1 - r]
    else:
        order = np.argsort(out_ids[0, :n])
        for r in range(n):
            ids[r] = out_ids[0, order[r]]
            vals[r] = out_vals[0, order[r]]
    bounds[1] = total
    return ids, vals, bounds


# ------------------------------------------------------------------- class
class ArraySuffixIndex:
    """:class:`~ibrl.metrics.suffix_index.SuffixIndex` in numpy arrays with numba kernels (same answers).

    ``add(symbol, previous_pool)`` as there; :meth:`neighbours` and
    :meth:`neighbours_local` answer a query directly in the layout the
    selector returns (see :func:`_flatten`).
    """

    def __init__(self, n_pools: int, cache: int):
        self.n_pools = n_pools
        self.cache = cache
        self.block_size = n_pools * (cache + 1)
        self.st = np.empty((1024, N_COLS), dtype=np.int32)
        self.st[0] = (0, -1, 0, -1, -1, -1, -1, -1, 1)  # the root owns no position
        self.ed = np.empty((1024, 3), dtype=np.int32)
        self.root = np.full(16, -1, dtype=np.int32)
        self.caches = np.zeros(1024, dtype=np.int32)
        self.pools = np.zeros(1024, dtype=np.uint8 if n_pools < 255 else np.int32)
        self.meta = np.zeros(6, dtype=np.int64)
        self.meta[M_STATES] = 1
        self.out_ids = np.zeros((n_pools, cache), dtype=np.int64)
        self.out_m = np.zeros((n_pools, cache), dtype=np.int64)
        self.out_s = np.zeros((n_pools, cache), dtype=np.float64)
        self.out_n = np.zeros(n_pools, dtype=np.int64)

    @property
    def size(self) -> int:
        return int(self.meta[M_SIZE])

    @property
    def touched(self) -> int:
        return int(self.meta[M_TOUCHED])

    def add(self, symbol: int, previous_pool: int) -> None:
        """Append the next position with ``symbol`` (int >= 0); the previous one votes in ``previous_pool`` (-1: none)."""
        if symbol >= self.root.shape[0]:
            grown = np.full(max(symbol + 1, 2 * self.root.shape[0]), -1, dtype=np.int32)
            grown[: self.root.shape[0]] = self.root
            self.root = grown
        size = int(self.meta[M_SIZE])
        if size >= self.pools.shape[0]:
            grown = np.zeros(self.pools.shape[0] + self.pools.shape[0] // 4 + 1024, dtype=self.pools.dtype)
            grown[: self.pools.shape[0]] = self.pools
            self.pools = grown
        self.st, self.ed, self.caches = _add(self.st, self.ed, self.root, self.caches, self.pools, self.meta,
                                             symbol, previous_pool, self.cache, self.block_size)

    def neighbours(self, episode_length: int, k: int, per_action: bool):
        """``(ids, match_lengths, bounds)`` of the newest position's neighbours (score = a function of the length)."""
        _query(self.st, self.caches, self.pools, self.meta, episode_length, self.n_pools, self.cache,
               self.out_ids, self.out_m, self.out_n)
        return _flatten(self.out_ids, self.out_m, self.out_n, per_action, k)

    def neighbours_local(self, episode_length: int, k: int, per_action: bool, features, local, table):
        """``(ids, scores, bounds)`` with WNNM's varying weights (``features`` indexed by time id)."""
        _query_local(self.st, self.pools, self.meta, episode_length, self.n_pools, self.cache, features, local,
                     table, self.out_ids, self.out_s, self.out_n)
        return _flatten(self.out_ids, self.out_s, self.out_n, per_action, k)

    def nbytes(self) -> int:
        """Bytes of the index's arrays (allocated)."""
        return sum(a.nbytes for a in (self.st, self.ed, self.root, self.caches, self.pools, self.meta))
