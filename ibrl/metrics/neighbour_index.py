"""A radius index over a growing, windowed set of points: tree blocks merged geometrically, plus a scanned tail.

Points are identified by consecutive integer ids (an instance chain's time
ids) and read through a callback, so the index stores no second copy of the
recent ones.  Ids up to the newest *block* sit in k-d trees, one per block
of consecutive ids; ids appended since (the *tail*) are scanned by brute
force.  When the tail holds more than ``tail`` ids it becomes a block, and
merges with the blocks before it while the newest of them holds at most
``growth`` times the merged ids (a log-structured merge): blocks shrink
geometrically from the oldest, each id is rebuilt into a tree O(log N)
times, and a query costs O(log N) tree queries plus ``tail`` scanned
rows, sublinear in N.

The answer is exact: the trees only propose candidates (their bound
padded by a relative 1e-9, far more than the last-bit differences of a
sum taken in another order), and every candidate is kept or dropped by the
squared distance :func:`sq_dist` computes, the function the metrics'
brute-force references use, so indexed and reference scores agree bit for
bit on which pairs are within reach and on their distances.

Two paths, one answer (``backend``): ``"numba"``, the compiled
:class:`~ibrl.metrics.kdtree.ArrayKDTree` blocks (every block and the tail
propose into one buffer, a few µs a query), and ``"brute"``, the reference:
every id in the window scanned by :func:`sq_dist`, O(N) a query, the
definition the trees are tested against.  ``"auto"`` (the default) answers
by brute force until the compiled kernels are ready
(:data:`ibrl.metrics.kdtree.KERNELS`, compiled in a background thread, so a
run never waits for them), then by the trees; with ``IBRL_NO_NUMBA=1`` it
stays on brute force.  Whichever path answers, the ids and distances are the
same.  Trees are caches: ``__getstate__`` drops them and they are rebuilt,
identically, on the next query.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from ibrl.core.errors import ConfigError
from ibrl.metrics import kdtree
from ibrl.core.state_io import state_class

try:  # np.einsum without its Python wrapper (about 2 µs a call on small arrays); the same function
    from numpy._core._multiarray_umath import c_einsum as _c_einsum
except ImportError:  # pragma: no cover - numpy moved it
    _c_einsum = np.einsum

BACKENDS = ("auto", "numba", "brute")
#: relative padding of the bounds the trees are queried with (their sums' last bits may differ from sq_dist's)
PAD = 1.0 + 1e-9
_NO_LABELS = np.empty(0, dtype=np.int64)


def resolve_backend(backend: str) -> str:
    """The path that answers now for ``backend``: ``"numba"`` or ``"brute"``; ConfigError if ``backend`` is unknown.

    ``"auto"``: the trees once :data:`ibrl.metrics.kdtree.KERNELS` are compiled (their
    compilation starts in the background on the first ask), brute force until then and
    without numba.  ``"numba"`` compiles first if need be (ConfigError without numba).
    """
    if backend not in BACKENDS:
        raise ConfigError(f"neighbour index: backend must be one of {BACKENDS}, got {backend!r}")
    if backend == "auto":
        return "numba" if kdtree.KERNELS.usable() else "brute"
    if backend == "numba" and not kdtree.KERNELS.wait():
        raise ConfigError("neighbour index: backend='numba' needs numba (unset IBRL_NO_NUMBA), or use 'auto'/'brute'")
    return backend


def sq_norm(diff: np.ndarray) -> np.ndarray:
    """Squared Euclidean norm of each row of ``diff`` (``(m, d)``): float64 ``(m,)``.

    The one definition every path ranks by (``einsum``; compiled code sums
    in its own order, so it only proposes candidates, see the module docstring).
    """
    return _c_einsum("ij,ij->i", diff, diff)


def sq_dist(points: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Squared Euclidean distance of each row of ``points`` (``(m, d)``) to ``x`` (``(d,)``), as :func:`sq_norm`: float64 ``(m,)``."""
    return sq_norm(np.asarray(points, dtype=np.float64) - x)


def scan_radius(points: np.ndarray, x: np.ndarray, r2: float) -> tuple[np.ndarray, np.ndarray]:
    """``(rows, sq)``: the rows of ``points`` with ``sq_dist <= r2`` to ``x``, rows ascending (brute force)."""
    sq = sq_dist(points, x)
    rows = np.flatnonzero(sq <= r2)
    return rows, sq[rows]


@state_class
class TreeBlocks:
    """k-d trees over consecutive row ranges ``[lo, hi)``, newest last, merged geometrically (see the module docstring).

    Each block is ``[lo, hi, points, tree]`` (``points``: float64 ``(hi -
    lo, d)``, ``tree``: None until first needed); :attr:`covered` is the end
    of the newest block.
    """

    def __init__(self, backend: str = "auto", tail: int = 256, growth: float = 4.0):
        if backend not in BACKENDS:
            raise ConfigError(f"neighbour index: backend must be one of {BACKENDS}, got {backend!r}")
        self.backend = backend
        self.tail, self.growth = tail, growth
        self.blocks: list = []
        self.covered = 0
        self.rebuilds = 0

    def __getstate__(self) -> dict:
        # trees are caches (foreign objects): dropped, rebuilt from the points on the next query
        return {**self.__dict__, "blocks": [[lo, hi, pts, None] for lo, hi, pts, _ in self.blocks]}

    @property
    def impl(self) -> str:
        """The path that answers now: ``"numba"`` (the trees) or ``"brute"`` (:func:`resolve_backend`)."""
        return resolve_backend(self.backend)

    def tree(self, block):
        """``block``'s tree, built if it was dropped."""
        if block[3] is None:
            block[3] = kdtree.ArrayKDTree(block[2])
        return block[3]

    def due(self, hi: int) -> bool:
        """Whether the rows ``[covered, hi)`` outgrew the tail."""
        return hi - self.covered > self.tail

    def absorb(self, read: Callable[[int, int], np.ndarray], lo: int, hi: int) -> int:
        """Make ``[covered, hi)`` a block, merged with the newest ones while they are at most ``growth`` times it.

        Blocks ending at or below ``lo`` are dropped (evicted); rows are
        read as ``read(a, b)``.  Returns the new block's first row.
        """
        self.blocks = [b for b in self.blocks if b[1] > lo]
        start = max(self.covered, lo)
        while self.blocks and self.blocks[-1][1] - self.blocks[-1][0] <= self.growth * (hi - start):
            start = max(self.blocks.pop()[0], lo)
        self.add(read, start, hi)
        return start

    def add(self, read: Callable[[int, int], np.ndarray], lo: int, hi: int) -> None:
        """Append the block ``[lo, hi)`` (after every block held), its tree built now; nothing if it is empty."""
        if hi > lo:
            pts = np.array(read(lo, hi), dtype=np.float64, order="C")
            self.blocks.append([lo, hi, pts, kdtree.ArrayKDTree(pts)])
            self.rebuilds += 1
        self.covered = max(self.covered, hi)

    def clear(self) -> None:
        self.blocks, self.covered = [], 0

    def nbytes(self) -> int:
        """Bytes of the blocks' point copies (the trees' own nodes not counted)."""
        return sum(b[2].nbytes for b in self.blocks)


@state_class
class RadiusIndex:
    """Exact fixed-radius queries over ids ``[lo, hi)`` of a growing point set (see the module docstring).

    Each :meth:`query` gets ``read(a, b) -> (b - a, d)`` float64 points of
    ids ``a .. b - 1`` (called only inside its ``[lo, hi)``), so the index
    holds no callback and pickles with its owner.

    Parameters
    ----------
    backend:
        Tree backend (one of :data:`BACKENDS`).
    tail:
        Ids scanned by brute force before they become a tree block (int >= 1).
    growth:
        Merge rule of the blocks (> 0; larger: fewer blocks, more rebuilding).
    """

    def __init__(self, backend: str = "auto", tail: int = 256, growth: float = 4.0):
        if isinstance(tail, bool) or not isinstance(tail, (int, np.integer)) or tail < 1:
            raise ConfigError(f"neighbour index: tail must be an integer >= 1, got {tail!r}")
        if not growth > 0:
            raise ConfigError(f"neighbour index: growth must be > 0, got {growth!r}")
        self.backend = backend
        self.tail = tail
        self.growth = growth
        self._blocks = TreeBlocks(backend, tail, growth)

    @property
    def rebuilds(self) -> int:
        """Trees built so far."""
        return self._blocks.rebuilds

    def query(self, read: Callable[[int, int], np.ndarray], x: np.ndarray, radius: float, lo: int, hi: int,
              labels: np.ndarray | None = None, modulus: int = 0, label: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """``(ids, sq)``: every id in ``[lo, hi)`` whose point has ``sq_dist <= radius**2``, ids ascending.

        ``hi`` must not decrease between calls and ``lo`` must not
        decrease either (ids below ``lo`` are gone for good).  With
        ``labels`` (int64), only ids ``u`` with ``labels[u % modulus]``
        (``labels[u]`` if ``modulus`` is 0) equal to ``label`` are returned
        (an agent's action match, filtered inside the compiled scan).
        """
        r2 = radius * radius
        blocks = self._blocks
        if blocks.impl == "numba":
            if blocks.due(hi):
                blocks.absorb(read, lo, hi)
            return self._query_compiled(read, x, r2, lo, hi, max(lo, blocks.covered), labels, modulus, label)
        # the reference: every id of the window scanned (the trees are built once the compiled path answers)
        ids, sq = scan_radius(read(lo, hi), x, r2) if hi > lo else (_NO_LABELS, np.empty(0))
        ids = ids + lo
        if labels is not None:
            same = labels[ids % modulus if modulus else ids] == label
            ids, sq = ids[same], sq[same]
        return ids, sq

    def _query_compiled(self, read, x, r2, lo, hi, start, labels, modulus, label):
        """:meth:`query` with every tree and the tail proposing into one buffer (ids and points), then one exact pass."""
        ids_buf, pts_buf = getattr(self, "_ids_buf", None), getattr(self, "_pts_buf", None)
        if ids_buf is None or ids_buf.shape[0] < hi - lo or pts_buf.shape[1] != x.shape[0]:  # scratch, regrown
            size = max(2 * (hi - lo), 1024)
            self._ids_buf, self._pts_buf = ids_buf, pts_buf = np.empty(size, dtype=np.int64), np.empty((size, x.shape[0]))
        bound = r2 * PAD
        count = 0
        blocks = self._blocks
        if labels is None:
            labels = _NO_LABELS
        for block in blocks.blocks:
            if block[1] > lo:
                tree = block[3] if block[3] is not None else blocks.tree(block)
                count = tree.radius_into(x, bound, lo - block[0], block[0], ids_buf, pts_buf, count, labels, modulus,
                                         label)
        if hi > start:
            count = kdtree.scan_radius_into(read(start, hi), x, bound, start, ids_buf, pts_buf, count, labels,
                                            modulus, label)
        if count == 0:
            return np.empty(0, dtype=np.int64), np.empty(0)
        cand = ids_buf[:count]
        sq = sq_dist(pts_buf[:count], x)  # the exact floats; the compiled sums only proposed
        near = sq <= r2
        cand, sq = cand[near], sq[near]
        # ids ascending: the ids are distinct, so one sort of (id, position) packed in an int64 (about twice
        # as fast as argsort and a gather); ids stay below 2**(63 - shift), i.e. 2**43 for a million candidates
        shift = max(int(cand.shape[0] - 1).bit_length(), 1)
        keys = np.sort((cand << shift) | np.arange(cand.shape[0], dtype=np.int64))
        return keys >> shift, sq[keys & ((1 << shift) - 1)]

    def __getstate__(self) -> dict:
        return {k: v for k, v in self.__dict__.items() if k not in ("_ids_buf", "_pts_buf")}  # scratch

    def nbytes(self) -> int:
        """Bytes of the blocks' point copies (the trees' own nodes not counted)."""
        return self._blocks.nbytes()
