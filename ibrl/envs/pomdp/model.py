"""A finite POMDP, stored sparse.

:class:`POMDPModel` is immutable and always valid: its constructor checks
shapes, that every probability lies in [0, 1] and that ``start``, each row
``T[a, s, :]`` and each row ``O[a, s', :]`` sums to 1 within ``atol``.  Nothing
invalid is ever half-built.

Conventions (those of Cassandra's ``.POMDP`` format):

- ``start[s]``            initial state distribution, shape ``(S,)``;
- ``T[a, s, s']``         P(s' | s, a), shape ``(A, S, S)``;
- ``O[a, s', o]``         P(o | s', a), the observation *after* taking ``a``
                          and landing in ``s'``, shape ``(A, S, Obs)``;
- ``R[a, s, s', o]``      the value the file gives that transition, shape
                          ``(A, S, S, Obs)``.

Storage grows with the entries, not with ``A * S * S * Obs``: ``T`` and ``O``
are :class:`~ibrl.envs.pomdp.sparse.SparseRows` (``T_rows``, ``O_rows``: CSR,
nonzeros only) and ``R`` is :class:`~ibrl.envs.pomdp.rewards.RewardRules`
(``R_rules``: the file's ``R:`` rules, evaluated on demand).  When the
rewards fit a small dense array (``R_compact``: every axis they do not depend
on collapsed to length 1, at most :data:`COMPACT_LIMIT` floats) that array is
kept too, for speed.  The attributes ``T``, ``O`` and ``R`` are dense
read-only views for small models and analysis: built on first use (``T`` and
``O`` are then kept), they cost ``A * S * S`` floats.  :attr:`POMDPModel.nbytes`
says what a model holds.

``values`` is ``"reward"`` or ``"cost"``; ``R`` holds the numbers as written.
:meth:`POMDPModel.reward` and :meth:`POMDPModel.expected_reward` always speak
in the *reward* sense (costs negated), which is what :class:`POMDPEnv` returns.
"""

from __future__ import annotations

import re

import numpy as np

from ibrl.core.errors import IbrlError
from ibrl.envs.pomdp.rewards import RewardRules
from ibrl.envs.pomdp.sparse import SparseRows

__all__ = ["POMDPModel", "POMDPModelError", "DEFAULT_ATOL", "COMPACT_LIMIT"]

#: Default tolerance on a probability row's sum: that of Cassandra's reference parser
#: (``EPSILON 0.00001`` in its grammar), which pomdp-solve and SARSOP build on.
DEFAULT_ATOL = 1e-5

#: Rewards are also kept as a dense compact array when it has at most this many floats.
COMPACT_LIMIT = 1 << 20

#: A name a ``.POMDP`` file can refer to: starts with a letter, no spaces/colons.
NAME_RE = re.compile(r"[A-Za-z_][\w\-.]*\Z")


class POMDPModelError(IbrlError, ValueError):
    """Arrays given to :class:`POMDPModel` do not form a valid POMDP."""


def _readonly(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


def compact_rewards(R: np.ndarray) -> np.ndarray:
    """Collapse every axis along which ``R`` is constant to length 1 (a copy)."""
    R = np.asarray(R, dtype=np.float64)
    for axis in range(R.ndim):
        if R.shape[axis] > 1:
            first = np.take(R, [0], axis=axis)
            if R.strides[axis] == 0 or np.array_equal(R, np.broadcast_to(first, R.shape)):
                R = first
    return np.ascontiguousarray(R)


def _names(names, n: int, what: str) -> tuple[str, ...]:
    if names is None:
        return tuple(str(i) for i in range(n))
    names = tuple(str(x) for x in names)
    if len(names) != n:
        raise POMDPModelError(f"{len(names)} {what} names given for {n} {what}s")
    if names != tuple(str(i) for i in range(n)):
        for x in names:
            if not NAME_RE.match(x) or x in _RESERVED:
                raise POMDPModelError(
                    f"{what} name {x!r} is not usable in a .POMDP file "
                    "(it must start with a letter and hold only letters, digits, '_', '-', '.')"
                )
        if len(set(names)) != n:
            dup = sorted({x for x in names if names.count(x) > 1})
            raise POMDPModelError(f"duplicate {what} names: {', '.join(dup)}")
    return names


#: Words of the format that cannot be names.
_RESERVED = frozenset(
    "discount values states actions observations start include exclude "
    "T O R uniform identity reset reward cost".split()
)




def _first_bad_entry(rows: SparseRows, letter: str) -> None:
    bad = ~((rows.data >= 0.0) & (rows.data <= 1.0))
    if bad.any():
        k = int(np.argmax(bad))
        r = int(np.searchsorted(rows.indptr, k, side="right")) - 1
        a, s = divmod(r, rows.shape[1])
        raise POMDPModelError(
            f"{letter}[{a}, {s}, {int(rows.indices[k])}] = {float(rows.data[k])!r} is not a probability in [0, 1]"
        )


def _as_rows(x, letter: str, shape_msg) -> SparseRows:
    if isinstance(x, SparseRows):
        return x
    arr = np.array(x, dtype=np.float64)
    if arr.ndim != 3:
        raise POMDPModelError(shape_msg(arr.shape))
    return SparseRows.from_dense(arr)


class POMDPModel:
    """A finite POMDP.  See the module docstring for the conventions and the storage.

    ``T`` and ``O`` may be dense arrays or :class:`SparseRows`; ``R`` may be
    any array broadcastable to ``(A, S, S, Obs)`` (e.g. shape ``(A, S, 1, 1)``
    for rewards of ``(a, s)`` only) or :class:`RewardRules`.  Names default
    to the indices as strings (``"0"``, ``"1"``, ...), which is how a file
    that declares ``states: 5`` is read.  ``atol`` is the tolerance the sums
    were checked with; it takes no part in equality.  Raises
    :class:`POMDPModelError`.
    """

    def __init__(
        self,
        T,
        O,  # noqa: E741 - the format's own letter
        R,
        start,
        discount: float = 0.95,
        values: str = "reward",
        state_names=None,
        action_names=None,
        observation_names=None,
        atol: float = DEFAULT_ATOL,
    ) -> None:
        T_rows = _as_rows(T, "T", lambda sh: f"T must have shape (A, S, S) with A, S >= 1, got {sh}")
        A, S, S2 = T_rows.shape
        if S != S2 or 0 in T_rows.shape:
            raise POMDPModelError(f"T must have shape (A, S, S) with A, S >= 1, got {T_rows.shape}")
        O_rows = _as_rows(O, "O", lambda sh: f"O must have shape (A={A}, S={S}, Obs), got {sh}")
        if O_rows.shape[:2] != (A, S) or O_rows.shape[2] == 0:
            raise POMDPModelError(f"O must have shape (A={A}, S={S}, Obs), got {O_rows.shape}")
        n_obs = O_rows.shape[2]
        start = np.array(start, dtype=np.float64)
        if start.shape != (S,):
            raise POMDPModelError(f"start must have shape ({S},), got {start.shape}")
        full = (A, S, S, n_obs)
        if isinstance(R, RewardRules):
            if R.shape != full:
                raise POMDPModelError(f"R rules are for the shape {R.shape}, not (A, S, S, Obs) = {full}")
            rules = R
            cshape = rules.compact_shape()
            Rc = compact_rewards(rules.compact()) if int(np.prod(cshape)) <= COMPACT_LIMIT else None
        else:
            R = np.asarray(R, dtype=np.float64)
            if R.ndim != 4 or any(r not in (1, f) for r, f in zip(R.shape, full)):
                raise POMDPModelError(f"R must be broadcastable to (A, S, S, Obs) = {full}, got {R.shape}")
            Rc = compact_rewards(R)
            if not np.all(np.isfinite(Rc)):
                raise POMDPModelError("R holds a non-finite value")
            rules = RewardRules.from_compact(Rc, full)
        discount = float(discount)
        if not 0.0 <= discount <= 1.0:
            raise POMDPModelError(f"discount must be in [0, 1], got {discount}")
        if values not in ("reward", "cost"):
            raise POMDPModelError(f"values must be 'reward' or 'cost', got {values!r}")
        atol = float(atol)
        for name, rows, what in (("T", T_rows, "from state"), ("O", O_rows, "in end state")):
            _first_bad_entry(rows, name)
            sums = rows.row_sums()
            off = np.abs(sums - 1.0) > atol
            if off.any():
                a, s = np.argwhere(off)[0]
                raise POMDPModelError(
                    f"{name} row for action {a} {what} {s} sums to {float(sums[a, s])!r}, not 1 (tolerance {atol:g})"
                )
        if not np.all((start >= 0.0) & (start <= 1.0)) or abs(start.sum() - 1.0) > atol:
            raise POMDPModelError(f"start must be a probability vector summing to 1, got sum {float(start.sum())!r}")
        start.setflags(write=False)
        if Rc is not None:
            Rc.setflags(write=False)
        set_ = object.__setattr__
        set_(self, "T_rows", T_rows)
        set_(self, "O_rows", O_rows)
        set_(self, "R_rules", rules)
        set_(self, "_R_compact", Rc)
        set_(self, "start", start)
        set_(self, "discount", discount)
        set_(self, "values", values)
        set_(self, "atol", atol)
        set_(self, "state_names", _names(state_names, S, "state"))
        set_(self, "action_names", _names(action_names, A, "action"))
        set_(self, "observation_names", _names(observation_names, n_obs, "observation"))
        set_(self, "_cache", {})

    def __setattr__(self, name, value):
        raise AttributeError(f"POMDPModel is immutable (cannot set {name!r})")

    def __delattr__(self, name):
        raise AttributeError(f"POMDPModel is immutable (cannot delete {name!r})")

    def __getstate__(self):
        return {k: v for k, v in self.__dict__.items() if k != "_cache"}  # views and caches are rebuilt

    def __setstate__(self, state):
        self.__dict__.update(state)
        self.__dict__["_cache"] = {}

    # ------------------------------------------------------------------ sizes
    @property
    def n_states(self) -> int:
        return self.T_rows.shape[1]

    @property
    def n_actions(self) -> int:
        return self.T_rows.shape[0]

    @property
    def n_observations(self) -> int:
        return self.O_rows.shape[2]

    @property
    def shape(self) -> tuple[int, int, int, int]:
        """``(A, S, S, Obs)``, the shape of ``R``."""
        A, S, _ = self.T_rows.shape
        return (A, S, S, self.O_rows.shape[2])

    @property
    def nbytes(self) -> int:
        """Bytes of every array the model holds now (sparse tables, rules, compact rewards, caches)."""
        n = self.T_rows.nbytes + self.O_rows.nbytes + self.R_rules.nbytes + self.start.nbytes
        if self._R_compact is not None:
            n += self._R_compact.nbytes
        for key in ("T", "O", "expected"):  # "R" is a broadcast view of the compact array
            if key in self._cache:
                n += self._cache[key].nbytes
        return int(n)

    # ------------------------------------------------------------ dense views
    def _cached(self, key, build):
        c = self._cache
        if key not in c:
            c[key] = build()
        return c[key]

    @property
    def T(self) -> np.ndarray:
        """Dense ``(A, S, S)`` transition array, read-only (built on first use and kept: ``A*S*S`` floats)."""
        return self._cached("T", lambda: _readonly(self.T_rows.dense()))

    @property
    def O(self) -> np.ndarray:  # noqa: E743 - the format's own letter
        """Dense ``(A, S, Obs)`` observation array, read-only (built on first use and kept)."""
        return self._cached("O", lambda: _readonly(self.O_rows.dense()))

    @property
    def R_compact(self) -> np.ndarray:
        """``R`` with every axis it does not depend on collapsed to length 1 (read-only).

        Raises :class:`POMDPModelError` when that array would exceed
        :data:`COMPACT_LIMIT` floats (use :meth:`reward` or ``R_rules``).
        """
        if self._R_compact is None:
            shape = self.R_rules.compact_shape()
            raise POMDPModelError(
                f"the rewards depend on too many axes to hold densely (compact shape {shape}, "
                f"{int(np.prod(shape)):,} floats > {COMPACT_LIMIT:,}); use reward(a, s, s2, o) or R_rules"
            )
        return self._R_compact

    @property
    def R(self) -> np.ndarray:
        """``R`` as a read-only broadcast view of :attr:`R_compact`, shape ``(A, S, S, Obs)``."""
        return self._cached("R", lambda: np.broadcast_to(self.R_compact, self.shape))

    # ---------------------------------------------------------------- rewards
    def reward(self, a: int, s: int, s2: int, o: int) -> float:
        """Reward (costs negated) of taking ``a`` in ``s``, landing in ``s2``, seeing ``o``."""
        if self._R_compact is not None:
            v = float(self.R[a, s, s2, o])
        else:
            v = self._cached("lookup", self.R_rules.lookup)(a, s, s2, o)
        return v if self.values == "reward" else -v

    def _raw_rewards(self, a, s, s2, o) -> np.ndarray:
        if self._R_compact is not None:
            return self.R[a, s, s2, o]
        return self.R_rules.values(a, s, s2, o)

    def expected_reward(self, a: int | None = None, s: int | None = None):
        """E[reward | a, s] over next states and observations.

        With no arguments, the whole ``(A, S)`` table (read-only; computed on
        first use from the nonzeros of ``T`` and ``O``).
        """
        E = self._cached("expected", self._expected_table)
        if a is None and s is None:
            return E
        return float(E[a, s])

    def _expected_table(self) -> np.ndarray:
        # E[r | a, s] = sum over nonzero T[a,s,s'] and O[a,s',o] of T O R, in the reward sense.
        T, O = self.T_rows, self.O_rows  # noqa: E741
        A, S, _ = T.shape
        by_o = (self._R_compact.shape[3] > 1) if self._R_compact is not None else (
            self.R_rules.compact_shape()[3] > 1)
        E = np.zeros((A, S))
        for a in range(A):
            lo, hi = T.indptr[a * S], T.indptr[(a + 1) * S]
            s = np.repeat(np.arange(S), np.diff(T.indptr[a * S:(a + 1) * S + 1]))
            s2, p = T.indices[lo:hi].astype(np.int64), T.data[lo:hi]
            if not by_o:  # O rows sum to 1: the observation drops out
                E[a] = np.bincount(s, weights=p * self._raw_rewards(a, s, s2, 0), minlength=S)
                continue
            starts = O.indptr[a * S + s2]
            counts = O.indptr[a * S + s2 + 1] - starts
            rep = np.repeat(np.arange(s2.size), counts)
            pos = starts[rep] + np.arange(rep.size) - np.repeat(np.cumsum(counts) - counts, counts)
            o, q = O.indices[pos].astype(np.int64), O.data[pos]
            r = self._raw_rewards(a, s[rep], s2[rep], o)
            E[a] = np.bincount(s[rep], weights=p[rep] * q * r, minlength=S)
        sign = 1.0 if self.values == "reward" else -1.0
        return _readonly(sign * E)

    # ------------------------------------------------------------ comparison
    def index(self, kind: str, ref: int | str) -> int:
        """Index of a state/action/observation given by name or index."""
        names = {"state": self.state_names, "action": self.action_names, "observation": self.observation_names}[kind]
        if isinstance(ref, str):
            try:
                return names.index(ref)
            except ValueError:
                raise POMDPModelError(f"unknown {kind} {ref!r}; {kind}s are: {', '.join(names)}") from None
        i = int(ref)
        if not 0 <= i < len(names):
            raise POMDPModelError(f"{kind} index {i} out of range 0..{len(names) - 1}")
        return i

    def _same_header(self, other: POMDPModel) -> bool:
        return (
            self.values == other.values
            and self.state_names == other.state_names
            and self.action_names == other.action_names
            and self.observation_names == other.observation_names
            and self.shape == other.shape
        )

    def _same_rewards(self, other: POMDPModel) -> bool:
        a, b = self._R_compact, other._R_compact
        if a is not None and b is not None:  # compact_rewards is canonical: equal R <=> equal compact arrays
            return a.shape == b.shape and np.array_equal(a, b)
        return a is None and b is None and self.R_rules == other.R_rules  # same rules (sufficient, not necessary)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, POMDPModel):
            return NotImplemented
        return (
            self._same_header(other)
            and self.discount == other.discount
            and np.array_equal(self.start, other.start)
            and self.T_rows == other.T_rows
            and self.O_rows == other.O_rows
            and self._same_rewards(other)
        )

    __hash__ = None  # type: ignore[assignment]

    def allclose(self, other: POMDPModel, rtol: float = 1e-9, atol: float = 1e-12) -> bool:
        """Same sizes, names and values, arrays equal within ``np.allclose`` tolerances (dense; small models)."""
        if not (self._same_header(other) and np.isclose(self.discount, other.discount, rtol=rtol, atol=atol)):
            return False
        if not all(
            np.allclose(x, y, rtol=rtol, atol=atol)
            for x, y in ((self.start, other.start), (self.T, other.T), (self.O, other.O))
        ):
            return False
        if self._R_compact is None or other._R_compact is None:
            return self._same_rewards(other)
        return bool(np.allclose(self.R, other.R, rtol=rtol, atol=atol))

    def __repr__(self) -> str:
        return (
            f"POMDPModel(n_states={self.n_states}, n_actions={self.n_actions}, "
            f"n_observations={self.n_observations}, discount={self.discount}, values={self.values!r})"
        )
