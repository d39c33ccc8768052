"""Rewards kept as the ``.POMDP`` format's own ``R:`` rules, evaluated on demand.

A rule is a pattern ``(a, s, s', o)`` where each entry is an index or ``-1``
(the file's ``*``), and a value block ``V`` of shape ``(n2, no)``:

- ``n2 == S`` only when the pattern's ``s'`` is ``*`` (the matrix form
  ``R: a : s`` followed by an ``S x Obs`` matrix), else ``1``;
- ``no == Obs`` only when the pattern's ``o`` is ``*`` (a row over the
  observations), else ``1``.

``R[a, s, s', o]`` is ``V[s' if n2 > 1 else 0, o if no > 1 else 0]`` of the
*last* rule whose pattern matches, or ``0`` when none does -- exactly the
format's "later entries override earlier ones".  Memory grows with the
values the file writes, not with ``A * S * S * Obs``.

Lookups go through an index: rules are grouped by which of the four
entries they fix (at most 16 groups, in practice two or three), and within a
group only the last rule of each key can win.  A scalar lookup is one dict
probe per group; :meth:`RewardRules.values` does the same for arrays of
queries with ``searchsorted``.
"""

from __future__ import annotations

import operator

import numpy as np

__all__ = ["RewardRules", "RuleLookup"]


def _readonly(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


def _collapse(b: np.ndarray) -> np.ndarray:
    """A 2-d block with each axis along which it is constant cut to length 1 (a canonical form)."""
    if b.ndim == 2:
        for k in (0, 1):
            if b.shape[k] > 1:
                first = np.take(b, [0], axis=k)
                if np.array_equal(b, np.broadcast_to(first, b.shape)):
                    b = first
    return b


class RewardRules:
    """An ordered list of ``R:`` rules over the shape ``(A, S, S, Obs)``.  Immutable.

    ``patterns``: int64 ``(n, 4)`` with ``-1`` for ``*``; ``blocks``: a
    sequence of ``n`` float arrays, each 2-d ``(n2, no)`` as described in the
    module docstring; a block constant along an axis is stored with that axis
    cut to length 1.  Raises ``ValueError`` for a pattern or block that does
    not fit the shape, or a non-finite value.
    """

    def __init__(self, shape: tuple[int, int, int, int], patterns, blocks) -> None:
        shape = tuple(int(x) for x in shape)
        patterns = np.asarray(patterns, dtype=np.int64).reshape(-1, 4)
        blocks = [_collapse(np.asarray(b, dtype=np.float64)) for b in blocks]
        if len(blocks) != len(patterns):
            raise ValueError(f"{len(patterns)} patterns but {len(blocks)} value blocks")
        if patterns.size and (np.any(patterns < -1) or np.any(patterns >= np.array(shape))):
            raise ValueError(f"a rule pattern is out of range for the shape {shape}")
        S, Z = shape[2], shape[3]
        sizes = np.zeros((len(blocks), 2), dtype=np.int64)
        for i, (p, b) in enumerate(zip(patterns, blocks)):
            if b.ndim != 2 or b.shape[0] not in (1, S if p[2] < 0 else 1) or b.shape[1] not in (1, Z if p[3] < 0 else 1):
                raise ValueError(f"rule {i}: a value block of shape {b.shape} does not fit the pattern {tuple(p)}")
            sizes[i] = b.shape
        values = np.concatenate([b.ravel() for b in blocks] + [np.zeros(1)])  # last: the "no rule" 0
        if not np.all(np.isfinite(values)):
            raise ValueError("a reward is not finite")
        offsets = np.zeros(len(blocks) + 1, dtype=np.int64)
        np.cumsum(sizes[:, 0] * sizes[:, 1], out=offsets[1:])
        self.shape = shape
        self.patterns = _readonly(patterns)
        self.sizes = _readonly(sizes)
        self.offsets = _readonly(offsets)
        self.values_flat = _readonly(values)

    # ---------------------------------------------------------------- build
    @classmethod
    def from_compact(cls, Rc: np.ndarray, shape: tuple[int, int, int, int]) -> RewardRules:
        """Rules equal to a compact array (axes of length 1 broadcast): one block per ``(a, s)`` cell."""
        Rc = np.asarray(Rc, dtype=np.float64)
        patterns, blocks = [], []
        for a in range(Rc.shape[0]):
            for s in range(Rc.shape[1]):
                pa = a if Rc.shape[0] > 1 else -1
                ps = s if Rc.shape[1] > 1 else -1
                patterns.append((pa, ps, -1, -1))
                blocks.append(Rc[a, s])
        return cls(shape, patterns, blocks)

    def __len__(self) -> int:
        return len(self.patterns)

    def block(self, i: int) -> np.ndarray:
        """The value block of rule ``i`` (read-only view)."""
        n2, no = self.sizes[i]
        return self.values_flat[self.offsets[i]:self.offsets[i + 1]].reshape(n2, no)

    @property
    def nbytes(self) -> int:
        return int(self.patterns.nbytes + self.sizes.nbytes + self.offsets.nbytes + self.values_flat.nbytes)

    # ------------------------------------------------------------- compact
    def compact_shape(self) -> tuple[int, int, int, int]:
        """Shape of the smallest dense array holding these rewards: an axis no rule fixes or varies along is 1."""
        p, sz = self.patterns, self.sizes
        need = [
            bool(np.any(p[:, 0] >= 0)),
            bool(np.any(p[:, 1] >= 0)),
            bool(np.any(p[:, 2] >= 0) or np.any(sz[:, 0] > 1)),
            bool(np.any(p[:, 3] >= 0) or np.any(sz[:, 1] > 1)),
        ]
        return tuple(n if k else 1 for n, k in zip(self.shape, need))  # type: ignore[return-value]

    def compact(self) -> np.ndarray:
        """The rewards as a dense array of :meth:`compact_shape` (the rules applied in order)."""
        cshape = self.compact_shape()
        Rc = np.zeros(cshape)
        for i, p in enumerate(self.patterns.tolist()):
            # (a, s) index the leading axes; s' and o keep their axes so that the (n2, no) block aligns
            lead = tuple(x if x >= 0 and c > 1 else slice(None) for x, c in zip(p[:2], cshape[:2]))
            tail = tuple(slice(x, x + 1) if x >= 0 and c > 1 else slice(None) for x, c in zip(p[2:], cshape[2:]))
            Rc[lead + tail] = self.block(i)
        return Rc

    # -------------------------------------------------------------- lookups
    def _groups(self):
        """``{mask: (axes, last rule per key)}``; keys are encoded as int64 over the fixed axes."""
        p = self.patterns
        groups = {}
        fixed = p >= 0
        for mask in {tuple(row) for row in fixed.tolist()}:
            axes = [k for k in range(4) if mask[k]]
            members = np.nonzero(np.all(fixed == np.array(mask), axis=1))[0]
            keys = self._encode(p[members][:, axes], axes)
            # the last rule of each key wins: unique over the reversed order
            rev_keys = keys[::-1]
            uniq, first = np.unique(rev_keys, return_index=True)
            groups[mask] = (axes, uniq, members[::-1][first])
        return groups

    def _encode(self, cols: np.ndarray, axes: list[int]) -> np.ndarray:
        key = np.zeros(cols.shape[0], dtype=np.int64)
        for j, k in enumerate(axes):
            key = key * self.shape[k] + cols[:, j]
        return key

    def values(self, a, s, s2, o) -> np.ndarray:
        """``R[a, s, s2, o]`` for equal-length integer arrays (broadcast), as float64."""
        a, s, s2, o = np.broadcast_arrays(*(np.asarray(x, dtype=np.int64) for x in (a, s, s2, o)))
        q = np.stack([a.ravel(), s.ravel(), s2.ravel(), o.ravel()], axis=1)
        best = np.full(q.shape[0], -1, dtype=np.int64)
        for axes, uniq, rule in self._groups().values():
            if not axes:
                best = np.maximum(best, rule[0])
                continue
            keys = self._encode(q[:, axes], axes)
            pos = np.minimum(np.searchsorted(uniq, keys), uniq.size - 1)
            hit = uniq[pos] == keys
            best = np.where(hit, np.maximum(best, np.where(hit, rule[pos], -1)), best)
        n = len(self)
        r = np.where(best < 0, n, best)  # n: the trailing 0 of values_flat
        sz = np.vstack([self.sizes, [[1, 1]]])
        n2, no = sz[r, 0], sz[r, 1]
        flat = self.offsets[r] + np.where(n2 > 1, q[:, 2], 0) * no + np.where(no > 1, q[:, 3], 0)
        return self.values_flat[flat].reshape(a.shape)

    def lookup(self, sign: float = 1.0) -> RuleLookup:
        """A picklable callable ``(a, s, s2, o) -> sign * R[a, s, s2, o]`` (a Python float)."""
        return RuleLookup(self, sign)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, RewardRules):
            return NotImplemented
        return (
            self.shape == other.shape
            and np.array_equal(self.patterns, other.patterns)
            and np.array_equal(self.sizes, other.sizes)
            and np.array_equal(self.values_flat, other.values_flat)
        )

    __hash__ = None  # type: ignore[assignment]

    def __repr__(self) -> str:
        return f"RewardRules(shape={self.shape}, rules={len(self)})"


class RuleLookup:
    """``(a, s, s2, o) -> float``: the winning rule's value, one dict probe per group of rules.

    Built once per env; holds plain dicts and lists so that a call costs a few
    hundred nanoseconds and the object pickles.
    """

    def __init__(self, rules: RewardRules, sign: float = 1.0) -> None:
        self.base = (-1, [[sign * 0.0]], False, False)
        self.tables = []
        for axes, uniq, members in rules._groups().values():
            entries = {}
            for key, i in zip(uniq.tolist(), members.tolist()):
                n2, no = rules.sizes[i]
                hit = (i, (sign * rules.block(i)).tolist(), bool(n2 > 1), bool(no > 1))
                entries[self._decode(key, axes, rules.shape)] = hit
            if not axes:
                self.base = entries[()]
            else:
                self.tables.append((operator.itemgetter(*axes), entries))

    @staticmethod
    def _decode(key: int, axes: list[int], shape) -> tuple | int:
        if not axes:
            return ()
        parts = []
        for k in reversed(axes):
            key, r = divmod(key, shape[k])
            parts.append(r)
        parts.reverse()
        return parts[0] if len(parts) == 1 else tuple(parts)  # itemgetter of one axis gives the bare int

    def __call__(self, a: int, s: int, s2: int, o: int) -> float:
        q = (a, s, s2, o)
        best = self.base
        for key, entries in self.tables:
            hit = entries.get(key(q))
            if hit is not None and hit[0] > best[0]:
                best = hit
        _, block, by_s2, by_o = best
        return block[s2 if by_s2 else 0][o if by_o else 0]
