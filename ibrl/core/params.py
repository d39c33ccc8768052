"""scikit-learn style parameter handling.

``__init__`` stores its arguments unchanged; :class:`Params` reads them back
from the signature, so objects are introspectable, clonable and printable,
and Hydra can build them from ``_target_`` with the same keyword names.
"""

from __future__ import annotations

import copy
import inspect
from typing import Any


class Params:
    """Mixin: ``get_params()``, ``clone()`` and a readable ``repr`` from ``__init__``'s signature."""

    @classmethod
    def _param_names(cls) -> list[str]:
        sig = inspect.signature(cls.__init__)
        return [
            p.name
            for p in sig.parameters.values()
            if p.name != "self" and p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD)
        ]

    def get_params(self) -> dict[str, Any]:
        """The constructor arguments, as stored."""
        return {name: getattr(self, name) for name in self._param_names()}

    def clone(self):
        """A fresh, unfitted object with the same parameters, sharing nothing with this one (scikit-learn's ``clone``).

        Each parameter is cloned in turn: a :class:`Params` object (a metric,
        a policy, an update rule) by its own ``clone()``, so it starts
        without learned or incremental state; lists, tuples and dicts item
        by item; anything else (a gymnasium space, an array) deep-copied.
        The clone is built by the constructor, so it is validated and, for
        an agent, seeded as the original was when it was built.
        """
        return type(self)(**{name: clone_param(value) for name, value in self.get_params().items()})

    def __repr__(self) -> str:
        args = ", ".join(f"{k}={v!r}" for k, v in self.get_params().items())
        return f"{type(self).__name__}({args})"


def clone_param(value: Any) -> Any:
    """A copy of one parameter that shares no state with ``value`` (see :meth:`Params.clone`)."""
    if isinstance(value, Params):
        return value.clone()
    if type(value) in (list, tuple):
        return type(value)(clone_param(v) for v in value)
    if type(value) is dict:
        return {k: clone_param(v) for k, v in value.items()}
    return copy.deepcopy(value)


def pop_private(obj: Any) -> dict[str, Any]:
    """Remove and return ``obj``'s private (``_``-prefixed) instance attributes.

    For a component loaded from a state file written when it kept running
    state in such attributes: the caller moves them into the bound state
    that holds them now, and the component keeps only its parameters.
    """
    return {name: obj.__dict__.pop(name) for name in [n for n in obj.__dict__ if n.startswith("_")]}
