"""Aliasing diagnostics: how many of an instance's neighbours share its true state.

An instance-based agent treats the instances its metric selects as "the same
situation".  When the env knows its hidden state and exposes it as
``info["true_state"]`` (the Khepera pose cell, a ``.POMDP`` hidden state),
the neighbourhood can be checked against it:

* ``purity``: the score-weighted share of the selected neighbours whose true
  state equals the current instance's (1: the metric only merges instances
  of the same state; low: it merges aliased states);
* ``distinct_states``: how many different true states lie behind the
  neighbourhood;
* ``neighbours``: how many neighbours were selected.

The neighbourhood is the union over actions (a per-action pool such as
NSM's votes with different instances for each action); a neighbour listed
for several actions counts once, with its score.  Neighbours whose true
state was not recorded are counted in ``neighbours`` but left out of
``purity`` and ``distinct_states``.  These numbers are for analysis: the
agent never acts on them.

:class:`TrueStateStore` is the agent-side record of the true state of every
stored instance; :func:`neighbourhood_purity` the pure computation;
:func:`ibrl.core.evaluation.aggregate_neighbourhood` the evaluation-side summary that goes into
``metrics.json``.
"""

from __future__ import annotations

import math
from typing import Any, Callable, Hashable, Iterable, Mapping, Sequence

import numpy as np

from ibrl.core.errors import ObservationError
from ibrl.core.state_io import state_class
from ibrl.core.sums import sequential_sum

#: The ``info`` key an env's true hidden state comes under.
TRUE_STATE_KEY = "true_state"


def true_state_of(info: Mapping | None) -> Hashable | None:
    """``info["true_state"]``, or ``None`` if ``info`` is missing or lacks it.

    Raises :class:`~ibrl.core.errors.ObservationError` if the value is not
    hashable (it is used as a dict key and compared with ``==``).
    """
    if info is None:
        return None
    state = info.get(TRUE_STATE_KEY)
    if state is not None:
        try:
            hash(state)
        except TypeError:
            raise ObservationError(
                f'info["{TRUE_STATE_KEY}"] must be hashable (an int or a tuple of ints), '
                f"got {type(state).__name__} {state!r}"
            ) from None
    return state


@state_class
class TrueStateStore:
    """The true state of each stored instance, keyed by the chain's time id.

    ``record(time_id, state, oldest_held)`` after each append (``state``
    ``None``: unknown, nothing stored); entries older than ``oldest_held``
    (the chain's ``start``, which moves as a capacity evicts instances) are
    dropped on the way, so the store holds what the chain holds.  O(1)
    amortised per call: the oldest pointer only moves forward.
    """

    def __init__(self):
        self._states: dict[int, Hashable] = {}
        self._oldest = 0

    def record(self, time_id: int, state: Hashable | None, oldest_held: int) -> None:
        states = self._states
        if not states:
            self._oldest = max(self._oldest, int(oldest_held))
        while self._oldest < oldest_held:
            states.pop(self._oldest, None)
            self._oldest += 1
        if state is not None and time_id >= oldest_held:
            states[int(time_id)] = state

    def __getstate__(self) -> dict:
        # Compact for state files: integer states (or equal-length tuples of them, as the Khepera's pose
        # cells) as one array in time-id order, the ids as a range when they are consecutive.
        states = self._states
        packed = _pack_states(states) if states else None
        if packed is None:
            return dict(self.__dict__)
        return {**{k: v for k, v in self.__dict__.items() if k != "_states"}, "_packed_states": packed}

    def __setstate__(self, state: dict) -> None:
        state = dict(state)
        packed = state.pop("_packed_states", None)
        if packed is not None:
            ids = packed["ids"]
            ids = range(ids["first"], ids["first"] + ids["n"]) if isinstance(ids, dict) else ids.tolist()
            values = packed["values"].tolist()
            if packed["tuples"]:
                values = [tuple(v) for v in values]
            state["_states"] = dict(zip(ids, values))
        self.__dict__.update(state)

    def get(self, time_id: int) -> Hashable | None:
        """The recorded true state of ``time_id``, ``None`` if unknown or evicted."""
        return self._states.get(int(time_id))

    def __len__(self) -> int:
        return len(self._states)


def _pack_states(states: dict) -> dict | None:
    """``TrueStateStore._states`` as arrays, or None when its values are not all ints / int tuples of one length."""
    values = list(states.values())
    if all(type(v) is int for v in values):
        tuples = False
    elif all(type(v) is tuple for v in values) and len({len(v) for v in values}) == 1 and \
            all(type(x) is int for v in values for x in v):
        tuples = True
    else:
        return None
    try:
        arr = np.array(values, dtype=np.int64)
    except OverflowError:
        return None
    arr = arr.astype(np.result_type(np.min_scalar_type(arr.min()), np.min_scalar_type(arr.max())), copy=False)
    ids = np.fromiter(states, dtype=np.int64, count=len(states))
    if ids[-1] - ids[0] + 1 == ids.shape[0] and (ids.shape[0] < 2 or bool((np.diff(ids) == 1).all())):
        ids = {"first": int(ids[0]), "n": int(ids.shape[0])}
    return {"ids": ids, "values": arr, "tuples": tuples}


def _union(ids_per_action: Iterable, scores_per_action: Iterable) -> dict[int, float]:
    """Each neighbour once, with its score (the first listing wins; a metric gives one score per id)."""
    union: dict[int, float] = {}
    seen_arrays: set[int] = set()
    for ids, scores in zip(ids_per_action, scores_per_action):
        if id(ids) in seen_arrays:  # a global pool shares one array across actions
            continue
        seen_arrays.add(id(ids))
        for i, s in zip(np.asarray(ids).tolist(), np.asarray(scores).tolist()):
            union.setdefault(int(i), float(s))
    return union


def neighbourhood_purity(ids_per_action: Sequence, scores_per_action: Sequence,
                         state_of: Callable[[int], Hashable | None], current: Hashable | None) -> dict[str, float]:
    """Purity, distinct true states and size of one neighbourhood.

    Parameters
    ----------
    ids_per_action, scores_per_action:
        A :class:`~ibrl.core.protocols.Neighbourhood`'s ``ids`` and
        ``scores`` (per action: int time ids, positive float scores).
    state_of:
        Time id -> recorded true state, ``None`` when unknown.
    current:
        The true state of the instance whose neighbourhood this is
        (``None``: unknown).

    Returns
    -------
    dict
        ``purity`` (float in [0, 1]; NaN with no neighbours, no known
        neighbour state or an unknown current state), ``distinct_states``
        (int, among the neighbours with a known state) and ``neighbours``
        (int, the size of the union).
    """
    union = _union(ids_per_action, scores_per_action)
    known = [(state_of(i), s) for i, s in union.items()]
    known = [(st, s) for st, s in known if st is not None]
    distinct = len({st for st, _ in known})
    total = sequential_sum(s for _, s in known)
    if current is None or not known or total <= 0:
        purity = math.nan
    else:
        purity = sequential_sum(s for st, s in known if st == current) / total
    return {"purity": float(purity), "distinct_states": int(distinct), "neighbours": int(len(union))}
