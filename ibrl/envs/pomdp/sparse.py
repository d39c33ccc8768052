"""Probability rows stored sparse: the ``T`` and ``O`` tables of a POMDP.

:class:`SparseRows` holds a tensor of shape ``(A, S, K)`` whose ``A * S``
rows are distributions over ``K`` outcomes, in compressed-sparse-row form:
row ``r = a * S + s`` is ``indices[indptr[r]:indptr[r + 1]]`` (strictly
increasing outcome indices, ``int32``) with ``data[...]`` (``float64``, none of
them zero).  Memory grows with the number of nonzero probabilities, never
with ``A * S * K``; the nonzeros of a row are in the order of the dense row,
so a cumulative sum over them equals the dense row's cumulative sum at those
positions, bit for bit (adding an exact ``0.0`` changes nothing).
"""

from __future__ import annotations

import numpy as np

__all__ = ["SparseRows"]


def _readonly(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


class SparseRows:
    """An ``(A, S, K)`` tensor of rows, CSR-style.  Immutable; arrays are read-only.

    ``indptr`` has shape ``(A * S + 1,)`` (int64, ``indptr[0] == 0``,
    non-decreasing); ``indices`` and ``data`` share shape ``(nnz,)``.  The
    constructor checks this structure (raises ``ValueError``); whether rows
    are probabilities is the model's business.
    """

    __slots__ = ("shape", "indptr", "indices", "data")

    def __init__(self, shape: tuple[int, int, int], indptr, indices, data) -> None:
        A, S, K = (int(x) for x in shape)
        indptr = np.ascontiguousarray(indptr, dtype=np.int64)
        indices = np.ascontiguousarray(indices, dtype=np.int32)
        data = np.ascontiguousarray(data, dtype=np.float64)
        if indptr.shape != (A * S + 1,) or indptr[0] != 0 or np.any(np.diff(indptr) < 0):
            raise ValueError(f"indptr must be a non-decreasing array of length {A * S + 1} starting at 0")
        if indices.shape != data.shape or indices.shape != (int(indptr[-1]),):
            raise ValueError(f"indices and data must both have length indptr[-1] = {int(indptr[-1])}")
        if indices.size:
            if indices.min() < 0 or indices.max() >= K:
                raise ValueError(f"an index is out of range 0..{K - 1}")
            same_row = np.ones(indices.size - 1, dtype=bool)  # step k: entry k -> k + 1
            starts = indptr[1:-1]
            same_row[starts[(starts > 0) & (starts < indices.size)] - 1] = False
            if np.any(np.diff(indices)[same_row] <= 0):
                raise ValueError("indices must increase strictly within each row")
        set_ = object.__setattr__
        set_(self, "shape", (A, S, K))
        set_(self, "indptr", _readonly(indptr))
        set_(self, "indices", _readonly(indices))
        set_(self, "data", _readonly(data))

    def __setattr__(self, name, value):
        raise AttributeError(f"SparseRows is immutable (cannot set {name!r})")

    def __getstate__(self):
        return (self.shape, self.indptr, self.indices, self.data)

    def __setstate__(self, state):
        shape, indptr, indices, data = state
        for name, value in (("shape", shape), ("indptr", indptr), ("indices", indices), ("data", data)):
            object.__setattr__(self, name, value)

    # ------------------------------------------------------------ building
    @classmethod
    def from_dense(cls, arr: np.ndarray) -> SparseRows:
        """The nonzeros of a dense ``(A, S, K)`` array (NaNs count as nonzero)."""
        arr = np.asarray(arr, dtype=np.float64)
        A, S, K = arr.shape
        flat = arr.reshape(A * S, K)
        rows, cols = np.nonzero(flat)
        indptr = np.zeros(A * S + 1, dtype=np.int64)
        np.cumsum(np.bincount(rows, minlength=A * S), out=indptr[1:])
        return cls((A, S, K), indptr, cols, flat[rows, cols])

    # ------------------------------------------------------------- reading
    @property
    def nnz(self) -> int:
        return int(self.data.size)

    @property
    def nbytes(self) -> int:
        """Bytes held by the three arrays."""
        return int(self.indptr.nbytes + self.indices.nbytes + self.data.nbytes)

    def row(self, a: int, s: int) -> tuple[np.ndarray, np.ndarray]:
        """``(indices, data)`` of row ``(a, s)``: read-only views."""
        r = a * self.shape[1] + s
        i, j = self.indptr[r], self.indptr[r + 1]
        return self.indices[i:j], self.data[i:j]

    def row_ids(self) -> np.ndarray:
        """For each stored entry, the flat row ``a * S + s`` it belongs to (int64, shape ``(nnz,)``)."""
        return np.repeat(np.arange(self.indptr.size - 1), np.diff(self.indptr))

    def row_sums(self) -> np.ndarray:
        """Sum of each row, shape ``(A, S)``."""
        A, S, _ = self.shape
        return np.bincount(self.row_ids(), weights=self.data, minlength=A * S).reshape(A, S)

    def dense(self) -> np.ndarray:
        """The full ``(A, S, K)`` array (a new, writable array: ``A * S * K`` floats)."""
        A, S, K = self.shape
        out = np.zeros((A * S, K))
        out[self.row_ids(), self.indices] = self.data
        return out.reshape(A, S, K)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, SparseRows):
            return NotImplemented
        return (
            self.shape == other.shape
            and np.array_equal(self.indptr, other.indptr)
            and np.array_equal(self.indices, other.indices)
            and np.array_equal(self.data, other.data)
        )

    __hash__ = None  # type: ignore[assignment]

    def __repr__(self) -> str:
        return f"SparseRows(shape={self.shape}, nnz={self.nnz})"
