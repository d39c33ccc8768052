"""Write a :class:`POMDPModel` as a canonical ``.POMDP`` text.

The output parses back (with :func:`parse_pomdp`) to a model equal to the one
written, bit for bit: floats are written with ``repr`` (shortest round-trip
form, always with a decimal point).  Layout: the preamble, ``start:`` as a full
distribution, one ``T: a`` and one ``O: a`` matrix per action, then rewards at
the coarsest granularity the model's rewards allow (``*`` for every axis they
do not depend on, zero entries left out).

Large sparse models are written in the format's sparse forms, so that the
text grows with the nonzeros: an action whose matrix has more than
:data:`MATRIX_LIMIT` cells and is less than a quarter full is written one
``T: a : s : s' p`` (``O: a : s' : o p``) line per nonzero, and rewards that
do not fit a small dense array are written as the model's own ``R:`` rules,
in order.
"""

from __future__ import annotations

import numpy as np

from ibrl.envs.pomdp.model import POMDPModel, POMDPModelError
from ibrl.envs.pomdp.sparse import SparseRows

__all__ = ["write_pomdp", "format_number", "MATRIX_LIMIT"]

#: Matrices with at most this many cells are always written whole.
MATRIX_LIMIT = 4096


def format_number(x: float) -> str:
    """Shortest text that reads back as exactly ``x``, with a decimal point."""
    r = repr(float(x))
    if "." in r or "inf" in r or "nan" in r:
        return r
    if "e" in r:
        m, e = r.split("e")
        return f"{m}.0e{e}"
    return r + ".0"


def _header(names: tuple[str, ...]) -> str:
    if names == tuple(str(i) for i in range(len(names))):
        return str(len(names))
    return " ".join(names)


def _rows(mat: np.ndarray) -> list[str]:
    return [" ".join(format_number(v) for v in row) for row in mat]


def write_pomdp(model: POMDPModel, comment: str | None = None) -> str:
    """The model as ``.POMDP`` text; ``comment`` (any lines) goes in a header comment."""
    out: list[str] = []
    if comment:
        out += [f"# {line}".rstrip() for line in comment.splitlines()]
        out.append("")
    out += [
        f"discount: {format_number(model.discount)}",
        f"values: {model.values}",
        f"states: {_header(model.state_names)}",
        f"actions: {_header(model.action_names)}",
        f"observations: {_header(model.observation_names)}",
        "",
        "start:",
        " ".join(format_number(p) for p in model.start),
        "",
    ]
    acts = model.action_names
    out += _table("T", model.T_rows, acts, model.state_names, model.state_names)
    out += _table("O", model.O_rows, acts, model.state_names, model.observation_names)
    try:
        Rc = model.R_compact
    except POMDPModelError:
        out += _rules(model)
        out.append("")
        return "\n".join(out)
    labels = (acts, model.state_names, model.state_names, model.observation_names)

    def label(axis: int, i: int) -> str:
        return "*" if Rc.shape[axis] == 1 else labels[axis][i]

    if Rc.shape[3] > 1:  # rewards depend on the observation: one row per (a, s, s')
        for a in range(Rc.shape[0]):
            for s in range(Rc.shape[1]):
                for s2 in range(Rc.shape[2]):
                    row = Rc[a, s, s2]
                    if row.any():
                        out.append(f"R: {label(0, a)} : {label(1, s)} : {label(2, s2)}")
                        out.append(" ".join(format_number(v) for v in row))
    else:
        for a, s, s2 in zip(*np.nonzero(Rc[..., 0])):
            out.append(f"R: {label(0, a)} : {label(1, s)} : {label(2, s2)} : * {format_number(Rc[a, s, s2, 0])}")
    out.append("")
    return "\n".join(out)


def _table(letter: str, rows: SparseRows, acts, row_names, col_names) -> list[str]:
    """``T:`` / ``O:`` lines: a whole matrix per action, or one line per nonzero for a large sparse one."""
    A, S, K = rows.shape
    out: list[str] = []
    for a, name in enumerate(acts):
        lo, hi = int(rows.indptr[a * S]), int(rows.indptr[(a + 1) * S])
        if S * K <= MATRIX_LIMIT or 4 * (hi - lo) >= S * K:
            out.append(f"{letter}: {name}")
            mat = np.zeros((S, K))
            for s in range(S):
                idx, p = rows.row(a, s)
                mat[s, idx] = p
            out += _rows(mat)
        else:
            for s in range(S):
                idx, p = rows.row(a, s)
                head = f"{letter}: {name} : {row_names[s]} : "
                out += [head + f"{col_names[j]} {format_number(v)}" for j, v in zip(idx.tolist(), p.tolist())]
        out.append("")
    return out


def _rules(model: POMDPModel) -> list[str]:
    """The model's ``R:`` rules in order (later ones override earlier ones when read back)."""
    rules = model.R_rules
    names = (model.action_names, model.state_names, model.state_names, model.observation_names)
    S, Z = model.n_states, model.n_observations
    out: list[str] = []
    for i, pattern in enumerate(rules.patterns.tolist()):
        a, s, s2, o = ("*" if x < 0 else names[k][x] for k, x in enumerate(pattern))
        V = rules.block(i)
        if V.shape[0] > 1:  # depends on s': the matrix form over (s', o)
            out.append(f"R: {a} : {s}")
            out += _rows(np.broadcast_to(V, (S, Z)))
        elif V.shape[1] > 1:  # a row over the observations
            out.append(f"R: {a} : {s} : {s2}")
            out.append(" ".join(format_number(v) for v in V[0]))
        else:
            out.append(f"R: {a} : {s} : {s2} : {o} {format_number(V[0, 0])}")
    return out
