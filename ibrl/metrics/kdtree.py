"""A k-d tree held in plain arrays, with numba-compiled build and queries (the optional ``fast`` extra).

:class:`ArrayKDTree` is the ``"numba"`` backend of
:mod:`ibrl.metrics.neighbour_index`.  Nodes are split at the midpoint of
their widest side (sliding to the nearest point when one side would be
empty), leaves hold at most ``leafsize`` points, and every node keeps its
bounding box, so a query prunes by the box's distance.  The points are
stored once more in leaf order, so a leaf scan reads contiguous memory.

The queries *propose*: a squared distance here is summed feature by
feature, which may differ in the last bits from numpy's ``einsum``, so the
callers (:mod:`ibrl.metrics.neighbour_index`, :class:`ibrl.agents.mfec.ECTable`)
pad their bounds by a relative 1e-9 and keep or drop each proposal by
numpy's distance.  A box is pruned only when its distance (a lower bound
of its points' sums in floating point too) exceeds the bound.

:data:`KERNELS` compiles them in a background thread when an index first
asks; until they are ready, and throughout with ``IBRL_NO_NUMBA=1``, the
index answers by brute force (the reference, the same answers).
"""

from __future__ import annotations

import numpy as np

from ibrl.core.compiled import AVAILABLE, Warmup, numba  # noqa: F401  (AVAILABLE: this path's switch, re-exported)


#: "no permutation" and "skip nothing" for the row loops (globals: numba freezes them as constants)
_NO_ROWS = np.empty(0, dtype=np.int64)
_NO_SKIP = np.empty(0, dtype=np.bool_)


def _build(points, leafsize):
    """``(perm, pts, starts, ends, children, box_lo, box_hi)``: the tree over ``points``; node 0 is the root.

    ``pts`` is ``points[perm]`` (rows in leaf order); node ``v`` holds rows
    ``starts[v]:ends[v]`` of it, its children are ``children[v]`` and
    ``children[v] + 1`` (-1: a leaf).
    """
    n, d = points.shape
    max_nodes = 2 * n + 1  # every leaf holds a point
    perm = np.arange(n)
    pts = points.copy()  # permuted along with perm, so every pass reads contiguous rows
    starts = np.zeros(max_nodes, dtype=np.int64)
    ends = np.zeros(max_nodes, dtype=np.int64)
    children = np.full(max_nodes, -1, dtype=np.int64)
    box_lo = np.zeros((max_nodes, d))
    box_hi = np.zeros((max_nodes, d))
    stack = np.zeros(max_nodes, dtype=np.int64)
    starts[0], ends[0] = 0, n
    n_nodes, top = 1, 1
    stack[0] = 0
    while top > 0:
        top -= 1
        node = stack[top]
        s, e = starts[node], ends[node]
        # the node's box: its points' extent (tight boxes prune far better on data near a low-dimensional set)
        for j in range(d):
            box_lo[node, j], box_hi[node, j] = pts[s, j], pts[s, j]
        for i in range(s + 1, e):
            for j in range(d):
                v = pts[i, j]
                if v < box_lo[node, j]:
                    box_lo[node, j] = v
                elif v > box_hi[node, j]:
                    box_hi[node, j] = v
        if e - s <= leafsize:
            continue
        # split the widest side at its midpoint
        dim, spread = 0, -1.0
        for j in range(d):
            if box_hi[node, j] - box_lo[node, j] > spread:
                dim, spread = j, box_hi[node, j] - box_lo[node, j]
        lo_dim, hi_dim = box_lo[node, dim], box_hi[node, dim]
        if spread <= 0.0:  # all points equal: a leaf, however many
            continue
        split = 0.5 * (lo_dim + hi_dim)
        i, k = s, e - 1
        while True:  # Hoare partition: rows with pts[., dim] < split to the left
            while i <= k and pts[i, dim] < split:
                i += 1
            while i <= k and pts[k, dim] >= split:
                k -= 1
            if i >= k:
                break
            _swap(pts, perm, i, k)
        if i == s:  # nothing below the split (rounding): the smallest row alone on the left
            best = s
            for m in range(s + 1, e):
                if pts[m, dim] < pts[best, dim]:
                    best = m
            _swap(pts, perm, s, best)
            i = s + 1
        left = n_nodes
        n_nodes += 2
        children[node] = left
        starts[left], ends[left] = s, i
        starts[left + 1], ends[left + 1] = i, e
        stack[top] = left
        stack[top + 1] = left + 1
        top += 2
    return (perm, pts, starts[:n_nodes].copy(), ends[:n_nodes].copy(), children[:n_nodes].copy(),
            box_lo[:n_nodes].copy(), box_hi[:n_nodes].copy())


def _swap(pts, perm, a, b):
    perm[a], perm[b] = perm[b], perm[a]
    for j in range(pts.shape[1]):
        pts[a, j], pts[b, j] = pts[b, j], pts[a, j]


def _box_sq(box_lo, box_hi, node, x):
    s = 0.0
    for j in range(x.shape[0]):
        if x[j] < box_lo[node, j]:
            g = box_lo[node, j] - x[j]
            s += g * g
        elif x[j] > box_hi[node, j]:
            g = x[j] - box_hi[node, j]
            s += g * g
    return s


def _radius_into(pts, perm, starts, ends, children, box_lo, box_hi, x, r2, min_row, offset, out_ids, out_pts, count,
                 labels, modulus, label):
    """Append ``offset + row`` for rows ``>= min_row`` with ``sq <= r2`` to ``out_ids`` (at ``count``, any order)
    and their points to ``out_pts``; returns the new count.

    If ``labels`` is not empty, only ids ``u`` with ``labels[u % modulus]``
    (``labels[u]`` if ``modulus`` is 0) equal to ``label`` are kept.
    """
    stack = np.empty(64, dtype=np.int64)
    stack[0], top = 0, 1
    while top > 0:
        top -= 1
        node = stack[top]
        if _box_sq(box_lo, box_hi, node, x) > r2:
            continue
        left = children[node]
        if left >= 0:
            if top + 2 > stack.shape[0]:
                stack = np.concatenate((stack, np.empty(stack.shape[0], dtype=np.int64)))
            stack[top] = left
            stack[top + 1] = left + 1
            top += 2
            continue
        count = _propose_rows(pts, perm, starts[node], ends[node], min_row, offset, x, r2, out_ids, out_pts, count,
                              labels, modulus, label)
    return count


def _scan_radius_into(points, x, r2, offset, out_ids, out_pts, count, labels, modulus, label):
    """:func:`_radius_into` by brute force over every row of ``points``."""
    return _propose_rows(points, _NO_ROWS, 0, points.shape[0], 0, offset, x, r2, out_ids, out_pts, count, labels,
                         modulus, label)


def _row_sq(points, i, x):
    """Squared distance of row ``i`` of ``points`` to ``x``, summed feature by feature in order."""
    s = 0.0
    for j in range(x.shape[0]):
        g = points[i, j] - x[j]
        s += g * g
    return s


def _propose_rows(points, perm, first, last, min_row, offset, x, r2, out_ids, out_pts, count, labels, modulus, label):
    """Append id ``offset + row`` and the point of each row ``first .. last - 1`` of ``points`` within ``r2`` and of
    ``label`` (``row`` is ``perm[i]`` for row ``i``, or ``i`` when ``perm`` is empty; rows ``< min_row`` are
    skipped); the new count.

    One loop per leaf (or scan), its body written out: a compiled helper called per point with the output
    arrays (inlined or not) was measured at about 10 times the cost of the distance itself.
    """
    d = x.shape[0]
    for i in range(first, last):
        row = perm[i] if perm.shape[0] else i
        if row < min_row:
            continue
        s = 0.0
        for j in range(d):  # _row_sq's order
            g = points[i, j] - x[j]
            s += g * g
        if s > r2:
            continue
        u = offset + row
        if labels.shape[0] and labels[u % modulus if modulus else u] != label:
            continue
        out_ids[count] = u
        for j in range(d):
            out_pts[count, j] = points[i, j]
        count += 1
    return count


def _offer(best_sq, best_row, count, s, row):
    """Insert ``(s, row)`` into the ascending top-``k`` lists (``k = len(best_sq)``, ``count`` held); the new count."""
    k = best_sq.shape[0]
    if count == k and (s > best_sq[k - 1] or (s == best_sq[k - 1] and row > best_row[k - 1])):
        return count
    m = count if count < k else k - 1
    while m > 0 and (best_sq[m - 1] > s or (best_sq[m - 1] == s and best_row[m - 1] > row)):
        best_sq[m] = best_sq[m - 1]
        best_row[m] = best_row[m - 1]
        m -= 1
    best_sq[m] = s
    best_row[m] = row
    return count + 1 if count < k else count


def _knn_into(pts, perm, starts, ends, children, box_lo, box_hi, x, skip, offset, best_sq, best_row, count):
    """Offer ``(sq, offset + row)`` of every row not in ``skip`` to the top-``k`` lists (by ``(sq, row)``); the new count."""
    k = best_sq.shape[0]
    stack = np.empty(64, dtype=np.int64)
    stack[0], top = 0, 1
    while top > 0:
        top -= 1
        node = stack[top]
        if count == k and _box_sq(box_lo, box_hi, node, x) > best_sq[k - 1]:
            continue
        left = children[node]
        if left >= 0:
            if top + 2 > stack.shape[0]:
                stack = np.concatenate((stack, np.empty(stack.shape[0], dtype=np.int64)))
            # the nearer child on top, so it is searched first and tightens the bound sooner
            if _box_sq(box_lo, box_hi, left, x) <= _box_sq(box_lo, box_hi, left + 1, x):
                stack[top], stack[top + 1] = left + 1, left
            else:
                stack[top], stack[top + 1] = left, left + 1
            top += 2
            continue
        count = _offer_rows(pts, perm, starts[node], ends[node], skip, offset, x, best_sq, best_row, count)
    return count


def _scan_knn_into(points, x, offset, best_sq, best_row, count):
    """:func:`_knn_into` by brute force over every row of ``points``."""
    return _offer_rows(points, _NO_ROWS, 0, points.shape[0], _NO_SKIP, offset, x, best_sq, best_row, count)


def _offer_rows(points, perm, first, last, skip, offset, x, best_sq, best_row, count):
    """Offer ``(sq, offset + row)`` of rows ``first .. last - 1`` of ``points`` (``row``: ``perm[i]``, or ``i`` when
    ``perm`` is empty; rows with ``skip[row]`` left out when ``skip`` is not empty) to the top-``k`` lists; the
    new count.  As :func:`_propose_rows`, one loop with its body written out; :func:`_offer` is called only for a
    sum that can enter the lists.
    """
    k = best_sq.shape[0]
    d = x.shape[0]
    for i in range(first, last):
        row = perm[i] if perm.shape[0] else i
        if skip.shape[0] and skip[row]:
            continue
        s = 0.0
        for j in range(d):  # _row_sq's order
            g = points[i, j] - x[j]
            s += g * g
        if count == k and s > best_sq[k - 1]:  # cannot enter (what _offer would decide first)
            continue
        count = _offer(best_sq, best_row, count, s, offset + row)
    return count


def _rows_knn_into(points, rows, x, best_sq, best_row, count):
    """:func:`_knn_into` by brute force over the given ``rows`` of ``points``."""
    k = best_sq.shape[0]
    for m in range(rows.shape[0]):
        row = rows[m]
        s = _row_sq(points, row, x)
        if count == k and s > best_sq[k - 1]:
            continue
        count = _offer(best_sq, best_row, count, s, row)
    return count


def _separated(best_sq, count, pad):
    """Whether each of the first ``count`` sums exceeds the one before by more than the relative ``pad``."""
    for i in range(1, count):
        if not best_sq[i] > best_sq[i - 1] * pad:
            return False
    return True


if AVAILABLE:
    _separated = numba.njit(cache=True)(_separated)
    _swap = numba.njit(cache=True, inline="always")(_swap)
    _box_sq = numba.njit(cache=True, inline="always")(_box_sq)
    _offer = numba.njit(cache=True, inline="always")(_offer)
    _row_sq = numba.njit(cache=True, inline="always")(_row_sq)
    _propose_rows, _offer_rows = numba.njit(cache=True)(_propose_rows), numba.njit(cache=True)(_offer_rows)
    _build, _radius_into, _scan_radius_into, _knn_into, _scan_knn_into, _rows_knn_into = (
        numba.njit(cache=True)(f)
        for f in (_build, _radius_into, _scan_radius_into, _knn_into, _scan_knn_into, _rows_knn_into))

#: brute-force scans with the trees' conventions (compiled when AVAILABLE)
scan_radius_into, scan_knn_into, rows_knn_into, separated = _scan_radius_into, _scan_knn_into, _rows_knn_into, _separated


_NO_LABELS = np.empty(0, dtype=np.int64)


class ArrayKDTree:
    """A k-d tree over ``points`` (``(n, d)`` float64, ``n >= 1``) whose queries propose candidates.

    Plain arrays only, so it pickles; built and queried by compiled code
    when :data:`AVAILABLE` (pure Python otherwise: correct, but slow; the
    index does not choose it then).  The ``*_into`` queries add to a
    caller's buffers, so several trees and scans make one answer.
    """

    def __init__(self, points: np.ndarray, leafsize: int = 32):
        points = np.ascontiguousarray(points, dtype=np.float64)
        self.perm, self.pts, self.starts, self.ends, self.children, self.box_lo, self.box_hi = _build(points, leafsize)
        self.n = points.shape[0]

    def radius_into(self, x, r2, min_row, offset, out_ids, out_pts, count, labels=_NO_LABELS, modulus=0,
                    label=0) -> int:
        """See :func:`_radius_into`."""
        return _radius_into(self.pts, self.perm, self.starts, self.ends, self.children, self.box_lo, self.box_hi,
                            x, r2, min_row, offset, out_ids, out_pts, count, labels, modulus, label)

    def knn_into(self, x, skip, offset, best_sq, best_row, count) -> int:
        """See :func:`_knn_into`."""
        return _knn_into(self.pts, self.perm, self.starts, self.ends, self.children, self.box_lo, self.box_hi,
                         x, skip, offset, best_sq, best_row, count)

    def propose_radius(self, x: np.ndarray, r2: float, min_row: int = 0) -> np.ndarray:
        """Rows ``>= min_row`` whose summed squared distance to ``x`` is ``<= r2``: int64, any order."""
        out, pts = np.empty(self.n, dtype=np.int64), np.empty((self.n, x.shape[0]))
        count = self.radius_into(x, r2, min_row, 0, out, pts, 0)
        return out[:count].copy()


def _compile_kernels() -> None:
    """Run every query of the tree once on small inputs of the types the index and ECTable pass."""
    rng = np.random.default_rng(0)
    points = rng.normal(size=(80, 2))
    tree = ArrayKDTree(points)
    x = np.zeros(2)
    ids, pts = np.empty(80, dtype=np.int64), np.empty((80, 2))
    labels = np.arange(80, dtype=np.int64) % 2
    for lab, modulus in ((_NO_LABELS, 0), (labels, 0), (labels, 7)):
        count = tree.radius_into(x, 1.0, 0, 0, ids, pts, 0, lab, modulus, 1)
        scan_radius_into(points, x, 1.0, 0, ids, pts, count, lab, modulus, 1)
    best_sq, best_row = np.empty(4), np.empty(4, dtype=np.int64)
    count = tree.knn_into(x, np.zeros(80, dtype=bool), 0, best_sq, best_row, 0)
    count = scan_knn_into(points[:10], x, 0, best_sq, best_row, count)
    count = rows_knn_into(points, np.arange(5, dtype=np.int64), x, best_sq, best_row, count)
    separated(best_sq, count, 1.0 + 1e-9)
    tree.propose_radius(x, 1.0)


#: The tree's kernels, compiled once per process in a background thread when an index first asks.
KERNELS = Warmup("the k-d tree", _compile_kernels, announce=True)
