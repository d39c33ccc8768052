"""Exact top-K neighbours by match length, without touching every candidate.

:class:`SuffixIndex` keeps an online suffix automaton (Blumer et al. 1985)
over a chain's instance *symbols* (one small int per instance: the id of
its hard-match key).  The automaton's suffix-link tree is the suffix tree
of the reversed symbol string, i.e. the tree of histories read backwards
that McCallum's USM grows: the positions ``i`` in the subtree of a state
``v`` are exactly those whose history ends with the strings of ``v``, so

    LCSuf(i, t) = len(lowest common ancestor of state(i) and state(t)).

The symbols of all episodes are concatenated; a match may not cross an
episode start, and since an episode's first symbol only equals another
episode's first symbol, the true match length is
``min(LCSuf(i, t), L_t)`` with ``L_t`` the length of ``t``'s episode so far.

Walking up from the newest instance's state therefore lists the candidates
in decreasing match length, one tree level at a time.  Within a level all
scores are equal (the score is a strictly increasing function of the
match length) and ties go to the most recent, so a level only has to
yield its few most recent positions per pool.  To get them without
enumerating the level, a state whose subtree holds ``>= cache`` positions
keeps, per pool, a ring of its ``cache`` most recent positions ("big"
state); a smaller subtree is enumerated through child lists (fewer than
``cache`` positions by definition).  Registering a position walks its
state's root path once (O(depth)); the query walks up until every pool
holds its ``cache`` neighbours.  Neither touches the candidates that cannot
enter the top K, so on aliased streams the cost per step follows the tree
depth (about the longest match), not the number of candidates.

Storage is ``array.array`` (4 bytes per int, no Python object per state).
Pure Python: no compiler, no optional extension.
"""

from __future__ import annotations

from array import array


class SuffixIndex:
    """Suffix automaton over symbols with per-state recency caches.

    Parameters
    ----------
    n_pools:
        Number of pools a position can vote in (1: one global pool;
        ``n_actions``: per next action).
    cache:
        Positions kept per pool by a big state (>= 1): the number of
        neighbours a query needs per pool.

    Use: :meth:`add` for each instance in time order (time ids 0, 1, ...),
    then :meth:`query` for the newest one.
    """

    def __init__(self, n_pools: int, cache: int):
        self.n_pools = n_pools
        self.cache = cache
        self.block_size = n_pools * (cache + 1)  # per pool: an insert counter, then the ring
        # per state (state 0 is the root)
        self.length = array("i", [0])
        self.link = array("i", [-1])
        self.edge_head = array("i", [-1])
        self.first_child = array("i", [-1])
        self.next_sibling = array("i", [-1])
        self.prev_sibling = array("i", [-1])
        self.block = array("i", [-1])  # offset of the state's caches in ``caches``, -1: small
        self.sub = array("i", [0])  # positions registered in the subtree
        self.is_clone = bytearray(b"\x01")  # the root owns no position either
        # per edge (transition of the automaton)
        self.edge_symbol = array("i")
        self.edge_target = array("i")
        self.edge_next = array("i")
        self.caches = array("i")
        self.last = 0  # state of the newest prefix
        self.size = 0  # positions added (the next time id)
        self.touched = 0  # positions looked at by the last query (for benchmarks)

    # ------------------------------------------------------------ automaton
    def _new_state(self, length: int, clone: bool) -> int:
        self.length.append(length)
        self.link.append(-1)
        self.edge_head.append(-1)
        self.first_child.append(-1)
        self.next_sibling.append(-1)
        self.prev_sibling.append(-1)
        self.block.append(-1)
        self.sub.append(0)
        self.is_clone.append(1 if clone else 0)
        return len(self.length) - 1

    def _edge(self, state: int, symbol: int) -> int:
        edge_symbol, edge_next = self.edge_symbol, self.edge_next
        e = self.edge_head[state]
        while e != -1 and edge_symbol[e] != symbol:
            e = edge_next[e]
        return e

    def _add_edge(self, state: int, symbol: int, target: int) -> None:
        self.edge_symbol.append(symbol)
        self.edge_target.append(target)
        self.edge_next.append(self.edge_head[state])
        self.edge_head[state] = len(self.edge_symbol) - 1

    def _attach(self, child: int, parent: int) -> None:
        """Set ``link[child] = parent`` and put ``child`` first in ``parent``'s child list."""
        self.link[child] = parent
        head = self.first_child[parent]
        self.next_sibling[child] = head
        self.prev_sibling[child] = -1
        if head != -1:
            self.prev_sibling[head] = child
        self.first_child[parent] = child

    def _detach(self, child: int) -> None:
        prev, nxt = self.prev_sibling[child], self.next_sibling[child]
        if prev == -1:
            self.first_child[self.link[child]] = nxt
        else:
            self.next_sibling[prev] = nxt
        if nxt != -1:
            self.prev_sibling[nxt] = prev

    def _extend(self, symbol: int) -> None:
        """Append ``symbol`` to the string (the standard online construction)."""
        length, link = self.length, self.link
        cur = self._new_state(length[self.last] + 1, False)
        p = self.last
        e = -1
        while p != -1:
            e = self._edge(p, symbol)
            if e != -1:
                break
            self._add_edge(p, symbol, cur)
            p = link[p]
        if p == -1:
            self._attach(cur, 0)
        else:
            q = self.edge_target[e]
            if length[p] + 1 == length[q]:
                self._attach(cur, q)
            else:
                clone = self._new_state(length[p] + 1, True)
                f = self.edge_head[q]
                while f != -1:
                    self._add_edge(clone, self.edge_symbol[f], self.edge_target[f])
                    f = self.edge_next[f]
                # the clone's subtree is q's plus cur's (cur holds nothing registered yet)
                self.sub[clone] = self.sub[q]
                if self.block[q] >= 0:
                    b = self.block[clone] = len(self.caches)
                    self.caches.extend(self.caches[self.block[q] : self.block[q] + self.block_size])
                parent = link[q]
                self._detach(q)
                self._attach(clone, parent)
                self._attach(q, clone)
                self._attach(cur, clone)
                while p != -1:
                    e = self._edge(p, symbol)
                    if e == -1 or self.edge_target[e] != q:
                        break
                    self.edge_target[e] = clone
                    p = link[p]
        self.last = cur

    # ------------------------------------------------------------ positions
    def _positions(self, state: int, skip: int, below: int) -> list:
        """Positions ``< below`` in the subtree of ``state``, minus the subtree of ``skip``."""
        length, is_clone, first_child, next_sibling = self.length, self.is_clone, self.first_child, self.next_sibling
        out, stack = [], [state]
        while stack:
            x = stack.pop()
            if not is_clone[x] and length[x] <= below:
                out.append(length[x] - 1)
            c = first_child[x]
            while c != -1:
                if c != skip:
                    stack.append(c)
                c = next_sibling[c]
        return out

    def _make_big(self, state: int, pool_of) -> None:
        """Give ``state`` its caches, from its (small) subtree."""
        b = self.block[state] = len(self.caches)
        caches, width = self.caches, self.cache + 1
        caches.extend([0] * self.block_size)
        for i in sorted(self._positions(state, -1, self.size)):
            p = pool_of(i)
            if p >= 0:
                base = b + p * width
                n = caches[base]
                caches[base + 1 + n % self.cache] = i
                caches[base] = n + 1

    def add(self, symbol: int, previous_pool: int, pool_of) -> None:
        """Append the next instance (time id :attr:`size`) with ``symbol``.

        ``previous_pool`` is the pool the previous position votes in, now
        that its successor is known (-1: it votes in none); ``pool_of(i)``
        gives it for any earlier position (used when a state turns big).
        The previous position is registered first, then the automaton is
        extended, so a query right after sees the positions ``< size - 1``
        of the new ``size``... i.e. every position before the newest.
        """
        if self.size:
            self._register(self.size - 1, previous_pool, pool_of)
        self._extend(symbol)
        self.size += 1

    def _register(self, i: int, pool: int, pool_of) -> None:
        sub, block, link, caches = self.sub, self.block, self.link, self.caches
        width, cache, threshold = self.cache + 1, self.cache, self.cache
        x = self.last  # the state of prefix i
        while x > 0:  # the root's level scores 0: it needs no counts
            s = sub[x] = sub[x] + 1
            b = block[x]
            if b >= 0:
                if pool >= 0:
                    base = b + pool * width
                    n = caches[base]
                    caches[base + 1 + n % cache] = i
                    caches[base] = n + 1
            elif s >= threshold:
                self._make_big(x, pool_of)
            x = link[x]

    # ---------------------------------------------------------------- query
    def query(self, episode_length: int, level_score, pool_of) -> list:
        """Per pool, the ``cache`` best ``(score, position)`` for the newest position, best first.

        Order: descending score, ties towards the most recent (descending
        position).  ``episode_length`` caps the match (no match crosses an
        episode start); ``level_score(m)`` is the score of match length
        ``m`` (strictly increasing); ``pool_of(i)`` the pool of position
        ``i`` (-1: none).  A pool holds fewer when fewer candidates exist.
        """
        length, link, block, caches, is_clone = self.length, self.link, self.block, self.caches, self.is_clone
        n_pools, cache, width = self.n_pools, self.cache, self.cache + 1
        newest = self.size - 1
        held = [[] for _ in range(n_pools)]
        taken: set = set()
        open_pools = n_pools
        touched = 0
        v = self.last
        while length[link[v]] >= episode_length:
            v = link[v]
        m = episode_length
        prev = -1
        while v > 0 and open_pools:
            score = level_score(m)
            b = block[v]
            if b >= 0:
                for p in range(n_pools):
                    got = held[p]
                    need = cache - len(got)
                    if need <= 0:
                        continue
                    base = b + p * width
                    n = caches[base]
                    j = n - 1
                    stop = max(n - cache, 0) - 1
                    while j > stop and need:
                        i = caches[base + 1 + j % cache]
                        touched += 1
                        if i not in taken:
                            taken.add(i)
                            got.append((score, i))
                            need -= 1
                        j -= 1
                    if not need:
                        open_pools -= 1
            else:
                found = self._positions(v, prev, newest)
                touched += len(found)
                found.sort(reverse=True)
                for i in found:
                    p = pool_of(i)
                    if p >= 0:
                        got = held[p]
                        if len(got) < cache:
                            taken.add(i)
                            got.append((score, i))
                            if len(got) == cache:
                                open_pools -= 1
            prev = v
            v = link[v]
            m = length[v]
        self.touched = touched
        return held

    def nbytes(self) -> int:
        """Bytes of the index's arrays (allocated)."""
        arrays = (self.length, self.link, self.edge_head, self.first_child, self.next_sibling, self.prev_sibling,
                  self.block, self.sub, self.edge_symbol, self.edge_target, self.edge_next, self.caches)
        return sum(a.itemsize * len(a) for a in arrays) + len(self.is_clone)
