"""A radius index over a growing, windowed set of points: a periodically rebuilt tree block plus a scanned tail.

Points are identified by consecutive integer ids (an instance chain's time
ids) and read through a callback, so the index stores no second copy of the
recent ones.  Ids ``[0, block_hi)`` (those still wanted) sit in a k-d tree
built once; ids ``[block_hi, hi)`` (the *tail*, appended since) are scanned
by brute force.  When the tail outgrows ``max(min_tail, tail_factor *
sqrt(block size))`` the block is rebuilt over everything held, so a query
costs O(log N + tail) and the rebuilds O(sqrt(N) log N) per step amortised:
sublinear in N.

The answer is exact: the tree only proposes candidates (its radius is
padded by a relative 1e-9), and every candidate is kept or dropped by the
squared distance :func:`sq_dist` computes, the same function the metrics'
brute-force references use, so indexed and reference scores agree bit for
bit on which pairs are within reach.

Trees come from ``backend``: ``"scipy"`` (:class:`scipy.spatial.cKDTree`,
default: one query costs a few µs) or ``"sklearn"``
(:class:`sklearn.neighbors.KDTree`: same answers, but each call validates
its input, ≈ 60 µs, which dominates a per-step query).
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np

from ibrl.core.errors import ConfigError

BACKENDS = ("scipy", "sklearn")
_PAD = 1.0 + 1e-9


def sq_dist(points: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Squared Euclidean distance of each row of ``points`` (``(m, d)``) to ``x`` (``(d,)``): float64 ``(m,)``."""
    diff = points - x
    return np.einsum("ij,ij->i", diff, diff)


def build_tree(points: np.ndarray, backend: str):
    """A k-d tree over ``points`` (``(n, d)`` float64) from ``backend`` (see the module docstring)."""
    if backend == "scipy":
        from scipy.spatial import cKDTree

        return cKDTree(points, leafsize=32, balanced_tree=False, compact_nodes=False)
    if backend == "sklearn":
        from sklearn.neighbors import KDTree

        return KDTree(points, leaf_size=32)
    raise ConfigError(f"neighbour index: backend must be one of {BACKENDS}, got {backend!r}")


def tree_radius(tree, x: np.ndarray, radius: float, backend: str) -> np.ndarray:
    """Row indices of the tree's points within ``radius`` (padded) of ``x``: int64, any order."""
    if backend == "scipy":
        return np.asarray(tree.query_ball_point(x, radius * _PAD), dtype=np.int64)
    return tree.query_radius(x[None, :], radius * _PAD)[0].astype(np.int64, copy=False)


def tree_knn(tree, x: np.ndarray, k: int, backend: str) -> tuple[np.ndarray, np.ndarray]:
    """``(rows, distances)`` of the ``k`` nearest tree points to ``x`` (``k`` <= tree size), nearest first."""
    if backend == "scipy":
        dist, rows = tree.query(x, k=k)
        return np.atleast_1d(rows).astype(np.int64), np.atleast_1d(dist)
    dist, rows = tree.query(x[None, :], k=k)
    return rows[0].astype(np.int64), dist[0]


class RadiusIndex:
    """Exact fixed-radius queries over ids ``[lo, hi)`` of a growing point set (see the module docstring).

    Each :meth:`query` gets ``read(ids) -> (len(ids), d)`` float64 points
    (called only for ids in its ``[lo, hi)``), so the index holds no
    callback and pickles with its owner.

    Parameters
    ----------
    backend, min_tail, tail_factor:
        Tree backend and rebuild rule.
    """

    def __init__(self, backend: str = "scipy", min_tail: int = 64, tail_factor: float = 4.0):
        if backend not in BACKENDS:
            raise ConfigError(f"neighbour index: backend must be one of {BACKENDS}, got {backend!r}")
        self.backend = backend
        self.min_tail = min_tail
        self.tail_factor = tail_factor
        self._tree = None
        self._block_ids = np.empty(0, dtype=np.int64)
        self._block_pts = np.empty((0, 0))
        self._block_hi = 0
        self.rebuilds = 0

    def _rebuild(self, read, lo: int, hi: int) -> None:
        ids = np.arange(lo, hi, dtype=np.int64)
        pts = np.ascontiguousarray(read(ids), dtype=np.float64)
        self._block_ids, self._block_pts, self._block_hi = ids, pts, hi
        self._tree = build_tree(pts, self.backend) if hi > lo else None
        self.rebuilds += 1

    def query(self, read: Callable[[np.ndarray], np.ndarray], x: np.ndarray, radius: float, lo: int,
              hi: int) -> tuple[np.ndarray, np.ndarray]:
        """``(ids, sq)``: every id in ``[lo, hi)`` whose point has ``sq_dist <= radius**2``, ids ascending.

        ``hi`` must not decrease between calls and ``lo`` must not
        decrease either (ids below ``lo`` are gone for good).
        """
        start = max(lo, self._block_hi)
        if hi - start > max(self.min_tail, self.tail_factor * math.sqrt(max(self._block_ids.shape[0], 1))):
            self._rebuild(read, lo, hi)
            start = hi
        r2 = radius * radius
        parts_ids, parts_sq = [], []
        if self._tree is not None:
            rows = tree_radius(self._tree, x, radius, self.backend)
            if rows.shape[0]:
                rows.sort()
                ids = self._block_ids[rows]
                if ids[0] < lo:  # evicted since the build
                    keep = ids >= lo
                    rows, ids = rows[keep], ids[keep]
                sq = sq_dist(self._block_pts[rows], x)
                if sq.shape[0] and sq.max() > r2:  # the tree's radius is padded: keep exactly <= r2
                    near = sq <= r2
                    ids, sq = ids[near], sq[near]
                parts_ids.append(ids)
                parts_sq.append(sq)
        if hi > start:
            ids = np.arange(start, hi, dtype=np.int64)
            sq = sq_dist(read(ids), x)
            near = np.flatnonzero(sq <= r2)
            parts_ids.append(ids[near])
            parts_sq.append(sq[near])
        if not parts_ids:
            return np.empty(0, dtype=np.int64), np.empty(0)
        if len(parts_ids) == 1:
            return parts_ids[0], parts_sq[0]
        return np.concatenate(parts_ids), np.concatenate(parts_sq)

    def __getstate__(self) -> dict:
        # The tree is a foreign object: state files hold plain data, so it is rebuilt from the block on
        # load; the block's ids are always arange(lo, hi) (_rebuild), so only lo is kept.
        state = {k: v for k, v in self.__dict__.items() if k not in ("_tree", "_block_ids")}
        ids = self._block_ids
        state["_block_lo"] = int(ids[0]) if ids.shape[0] else self._block_hi
        return state

    def __setstate__(self, state: dict) -> None:
        state = dict(state)
        lo = state.pop("_block_lo")
        self.__dict__.update(state)
        self._block_ids = np.arange(lo, self._block_hi, dtype=np.int64)
        # The same points give the same tree, so queries stay bit-identical.
        self._tree = build_tree(self._block_pts, self.backend) if self._block_pts.shape[0] else None

    def nbytes(self) -> int:
        """Bytes of the block copy (the tree's own nodes not counted)."""
        return self._block_ids.nbytes + self._block_pts.nbytes
