"""Probability rows while a ``.POMDP`` file is read, and the row-sum rule.

:class:`RowStore` collects the rows of ``T`` (or ``O``) as the parser meets
them, in memory proportional to what the file writes: a row is ``None``
(never set), a pair of arrays ``(indices, values)`` of its nonzeros (a whole
row or matrix written at once; identical rows share one pair) or a dict
(a row edited entry by entry).  Later writes override earlier ones.

The row-sum rule (:func:`classify_sums`), the same for ``T``, ``O`` and
``start``: a row whose sum is 1 up to the rounding of adding its entries is
kept as written; one off by at most ``min(atol, RENORMALISE_MAX)`` is
renormalised (divided by its sum: the file's numbers were rounded); one off
by more but within a larger, user-given ``atol`` is kept as written (the
caller asked for it); anything beyond ``atol`` is refused.
"""

from __future__ import annotations

import numpy as np

__all__ = ["RowStore", "classify_sums", "RENORMALISE_MAX"]

#: Rows off by at most this much are renormalised: Cassandra's reference parser
#: accepts sums within ``EPSILON = 0.00001``, i.e. the rounding of a written row.
RENORMALISE_MAX = 1e-5

_EPS = float(np.finfo(np.float64).eps)

ROW_KEPT, ROW_RENORMALISED, ROW_LOOSE, ROW_BAD = 0, 1, 2, 3


def classify_sums(sums: np.ndarray, nnz: np.ndarray, atol: float) -> np.ndarray:
    """For each row: ``ROW_KEPT``, ``ROW_RENORMALISED``, ``ROW_LOOSE`` (kept, beyond 1e-5) or ``ROW_BAD``.

    ``sums`` are the rows' sums (any summation order), ``nnz`` their numbers
    of nonzero entries; the rounding slack is ``2 * nnz * eps`` (a bound on
    the error of the numbers *and* of the sum).
    """
    dev = np.abs(np.asarray(sums, dtype=np.float64) - 1.0)
    slack = 2.0 * np.maximum(np.asarray(nnz), 1) * _EPS
    out = np.full(dev.shape, ROW_KEPT, dtype=np.int8)
    out[dev > slack] = ROW_RENORMALISED
    out[(dev > min(atol, RENORMALISE_MAX)) & (dev > slack)] = ROW_LOOSE
    out[(dev > atol) & (dev > slack)] = ROW_BAD
    return out


class RowStore:
    """``n_rows`` rows over ``width`` outcomes; row ``r = a * S + s``."""

    def __init__(self, n_rows: int, width: int) -> None:
        self.rows: list = [None] * n_rows
        self.line = [0] * n_rows  # the last line that set each row (0: never); a list: set per entry
        self.width = width

    def set_rows(self, ids, idx: np.ndarray, val: np.ndarray, line: int) -> None:
        """Rows ``ids`` (an int or an int array) become the row with nonzeros ``idx``/``val``."""
        pair = (idx, val)
        if isinstance(ids, int):
            self.rows[ids] = pair
            self.line[ids] = line
        else:
            rows, lines = self.rows, self.line
            for r in ids.tolist():
                rows[r] = pair
                lines[r] = line

    def set_dense_rows(self, ids, row: np.ndarray, line: int) -> None:
        """Like :meth:`set_rows` from a dense row."""
        nz = np.flatnonzero(row)
        self.set_rows(ids, nz, np.asarray(row, dtype=np.float64)[nz], line)

    def set_matrix(self, ids_by_row: list, mat: np.ndarray, line: int) -> None:
        """Row ``k`` of the dense matrix ``mat`` goes to the rows ``ids_by_row[k]``."""
        rr, cc = np.nonzero(mat)
        bounds = np.searchsorted(rr, np.arange(mat.shape[0] + 1))
        vals = mat[rr, cc]
        for k, ids in enumerate(ids_by_row):
            i, j = bounds[k], bounds[k + 1]
            self.set_rows(ids, cc[i:j], vals[i:j], line)

    def set_entry(self, ids, j: int, p: float, line: int) -> None:
        """Entry ``j`` of rows ``ids`` becomes ``p``."""
        rows, lines = self.rows, self.line
        for r in ([ids] if isinstance(ids, int) else ids.tolist()):
            row = rows[r]
            if not isinstance(row, dict):
                row = {} if row is None else dict(zip(row[0].tolist(), row[1].tolist()))
                rows[r] = row
            row[j] = p
            lines[r] = line

    def to_csr(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(indptr, indices, data)``: the rows' nonzeros in increasing index order."""
        counts = np.zeros(len(self.rows), dtype=np.int64)
        idx_parts, val_parts = [], []
        for r, row in enumerate(self.rows):
            if row is None:
                continue
            if isinstance(row, dict):
                keys = sorted(k for k, v in row.items() if v != 0.0)
                idx, val = np.array(keys, dtype=np.int64), np.array([row[k] for k in keys], dtype=np.float64)
            else:
                idx, val = row
            counts[r] = idx.size
            idx_parts.append(idx)
            val_parts.append(val)
        indptr = np.zeros(len(self.rows) + 1, dtype=np.int64)
        np.cumsum(counts, out=indptr[1:])
        indices = np.concatenate(idx_parts) if idx_parts else np.zeros(0, dtype=np.int64)
        data = np.concatenate(val_parts) if val_parts else np.zeros(0)
        return indptr, indices, data
