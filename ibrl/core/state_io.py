"""State trees as JSON plus numpy arrays: files that are safe to load.

Run checkpoints and agent files hold a *state tree*: the objects of a run
(agent, arbiter, counters) taken apart into plain data.  :func:`encode`
turns a tree into a JSON-able document and a dict of numpy arrays (stored
as an ``.npz`` read with ``allow_pickle=False``); :func:`decode` builds the
tree back.  Loading never runs code from the file: the JSON parser and
numpy's array reader only make data, and the only classes ever built are
those of an explicit allow-list, read from the registrations: the classes
registered in :mod:`ibrl.core.registry` (every kind: metrics, update rules,
policies, selectors, estimators, agents, behaviours, envs; plugins' entry
points included), those decorated with :func:`state_class` (a component's
helper objects), core's own data classes (:data:`CORE_CLASSES`) and the
dependencies' data classes components hold (:data:`FOREIGN_CLASSES`: the
gymnasium spaces),
through ``cls.__new__(cls)`` and then ``__setstate__(state)`` or
``__dict__.update(state)`` with the decoded state.

What a tree may hold (anything else raises :class:`StateError` at save time,
naming the path to the offending value):

* ``None``, ``bool``, ``int``, ``float`` (NaN and infinities included), ``str``, ``bytes``;
* ``list``, ``tuple``, ``dict`` (any keys the tree may hold: tabular Q tables
  key on tuples and bytes), ``set``, ``frozenset``, ``collections.deque``;
* numpy arrays of a non-object dtype, numpy scalars and dtypes,
  ``array.array`` and ``bytearray`` (stored as arrays);
* ``numpy.random.Generator`` (its bit generator's name and state);
* instances of allow-listed classes; the state of an instance is its
  ``__getstate__()`` if its class defines one, else its ``__dict__``.  A
  component whose attributes hold foreign objects (a scipy tree, a
  compiled container) drops them in ``__getstate__`` and rebuilds them.

Objects that appear twice (the same array held by two components) are
stored once and come back shared, as with pickle; cycles through objects,
lists, dicts and sets are restored.

The document's nodes: ``null``, booleans, numbers and strings are
themselves; every container is a JSON object whose key ``"$"`` names its
kind: ``{"$": "dict", "id": 0, "map": {...}}`` (``str`` keys),
``{"$": "dict", "id": 1, "items": [[key, value], ...]}`` (other keys),
``{"$": "tuple", "items": [...]}``, ``{"$": "array", "npz": "a3"}`` (or
inline ``dtype``/``shape``/``b64`` for small ones), ``{"$": "object",
"class": "ibrl.agents.instance.InstanceAgent", "id": 5, "state": ...}``,
``{"$": "ref", "id": 3}`` for the second sighting of object 3, ...
"""

from __future__ import annotations

import array as pyarray
import base64
import collections
import importlib
import math
import struct
from typing import Any, Callable

import numpy as np

from ibrl.core.errors import ChainFormatError, IbrlError

__all__ = ["StateError", "state_class", "encode", "decode", "is_state_class", "allowed_classes"]

#: Arrays up to this many bytes are written inline in the JSON (base64); larger ones go to the ``.npz``.
INLINE_ARRAY_BYTES = 256

#: Core's own classes a state file may hold, as ``"module:qualname"`` (core names nothing above it:
#: the other layers' classes are allowed by registering them, see :func:`_resolve`).
CORE_CLASSES: tuple[str, ...] = (
    "ibrl.core.chain:InstanceChain",
    "ibrl.core.chain:Instance",
    "ibrl.core.encoders:Encoder",
    "ibrl.core.encoders:BinningEncoder",
    "ibrl.core.encoders:ScalingEncoder",
    "ibrl.core.running_scale:RunningScale",
    "ibrl.core.encoders:_Part",
    "ibrl.core.protocols:Neighbourhood",
    "ibrl.core.protocols:PolicyContext",
    "ibrl.core.protocols:MetricOnChain",
    "ibrl.core.protocols:UpdateOnChain",
    "ibrl.core.arbiter:Arbiter",
    "ibrl.core.arbiter:Decision",
)

#: Data classes of dependencies that components hold (an agent's observation and action spaces);
#: imported only when a file names one.
FOREIGN_CLASSES: tuple[str, ...] = (
    "gymnasium.spaces.discrete:Discrete",
    "gymnasium.spaces.box:Box",
    "gymnasium.spaces.multi_discrete:MultiDiscrete",
    "gymnasium.spaces.multi_binary:MultiBinary",
    "gymnasium.spaces.tuple:Tuple",
    "gymnasium.spaces.dict:Dict",
)

#: the package whose own modules a state file's class names may cause to be imported (see :func:`_resolve`)
_OWN_PACKAGE = __name__.split(".")[0]

_BIT_GENERATORS = {"PCG64": np.random.PCG64, "PCG64DXSM": np.random.PCG64DXSM, "MT19937": np.random.MT19937,
                   "Philox": np.random.Philox, "SFC64": np.random.SFC64}

#: classes registered with :func:`state_class`, by "module.qualname"
_REGISTERED: dict[str, type] = {}


class StateError(IbrlError, TypeError):
    """A value cannot go into a state file (raised when saving; the message names its path in the tree)."""


def _name(cls: type) -> str:
    return f"{cls.__module__}.{cls.__qualname__}"


def state_class(cls: type) -> type:
    """Class decorator: allow instances of ``cls`` in state files; returns ``cls``.

    For the helper objects a component holds (an index, a table, a run's
    counters).  Components themselves need nothing more than their
    registration in :mod:`ibrl.core.registry`.
    """
    if not isinstance(cls, type):
        raise TypeError(f"state_class decorates a class, got {cls!r}")
    _REGISTERED[_name(cls)] = cls
    return cls


def _by_name(specs: tuple[str, ...]) -> dict[str, str]:
    return {spec.replace(":", "."): spec for spec in specs}


_NAMED = {**_by_name(CORE_CLASSES), **_by_name(FOREIGN_CLASSES)}


def _import_spec(spec: str) -> Any:
    module, qualname = spec.split(":")
    obj: Any = importlib.import_module(module)
    for part in qualname.split("."):
        obj = getattr(obj, part, None)
    return obj


def _registered_components(load: bool, rediscover: bool = False) -> dict[str, type]:
    """The classes registered in any registry of :mod:`ibrl.core.registry`, by ``module.qualname``.

    ``load=False``: those imported already, and the lazy built-ins by the
    name their registration gives (imported when one is asked for);
    ``load=True`` imports the plugins' entry points too, and ``rediscover``
    first looks for entry points again (a plugin put on ``sys.path`` since
    the registries first looked).
    """
    from ibrl.core.registry import REGISTRIES

    found: dict[str, Any] = {}
    for registry in REGISTRIES.values():
        if rediscover:
            registry.refresh()
        items = registry.load_all() if load else registry.items()
        for obj in items.values():
            if isinstance(obj, type):
                found[_name(obj)] = obj
        if not load:
            for reg_name, spec in registry.lazy_targets().items():
                found.setdefault(spec.replace(":", "."), (registry, reg_name))
    return found


def allowed_classes(load: bool = False) -> list[str]:
    """The names (``module.qualname``) a state file may hold now; ``load`` imports the plugins first.

    Classes decorated with :func:`state_class` in modules not imported yet
    are not listed (they are found when a file names them).
    """
    return sorted({*_REGISTERED, *_NAMED, *_registered_components(load=load)})


def is_state_class(cls: type) -> bool:
    """Whether instances of ``cls`` may go into a state file (see :func:`_resolve` for the allow-list)."""
    return _resolve(_name(cls), load=False) is cls


def _known(name: str) -> type | None:
    if name in _REGISTERED:
        return _REGISTERED[name]
    if name in _NAMED:
        return _import_spec(_NAMED[name])
    entry = _registered_components(load=False).get(name)
    if isinstance(entry, tuple):  # a lazy built-in: import it through its registry
        registry, reg_name = entry
        entry = registry.get(reg_name)
    return entry


def _resolve(name: str, load: bool = True) -> type | None:
    """The allow-listed class called ``name`` (``module.qualname``), or None; never builds anything else.

    The allow-list is read from the registrations (module docstring).  A
    name inside ibrl that is not registered yet may be in a module not
    imported yet (a file read in a fresh process): with ``load``, that
    module of ibrl is imported -- ibrl's own code, which registers what it
    defines -- and the name looked up again; then the plugins' entry points
    are imported.  Modules outside ibrl are never imported because a file
    names them.
    """
    cls = _known(name)
    if cls is None and load:
        if name.split(".")[0] == _OWN_PACKAGE:
            _import_own_module_of(name)
            cls = _known(name)
        if cls is None:
            cls = _registered_components(load=True).get(name) or \
                _registered_components(load=True, rediscover=True).get(name)
    if not isinstance(cls, type) or _name(cls) != name:
        return None
    return cls


def _import_own_module_of(name: str) -> None:
    """Import the longest module of ibrl that ``name`` starts with (nothing if there is none).

    Never a ``__main__`` (or other dunder) module: importing one may run a program.
    """
    import importlib.util

    parts = name.split(".")
    if any(p.startswith("__") for p in parts):
        return
    for i in range(len(parts) - 1, 0, -1):
        module = ".".join(parts[:i])
        try:
            if importlib.util.find_spec(module) is None:
                continue
            importlib.import_module(module)
        except (ImportError, ValueError):
            continue
        return


# ---------------------------------------------------------------- encoding
class _Encoder:
    def __init__(self):
        self.arrays: dict[str, np.ndarray] = {}
        self.memo: dict[int, int] = {}  # id(obj) -> node id
        self.keep: list[Any] = []  # keeps encoded objects alive so their ids stay unique

    def _remember(self, obj: Any, node: dict) -> dict:
        node["id"] = len(self.memo)
        self.memo[id(obj)] = node["id"]
        self.keep.append(obj)
        return node

    def array_node(self, arr: np.ndarray, path: str) -> dict:
        if arr.dtype.hasobject or arr.dtype.fields is not None:
            raise StateError(f"{path}: numpy arrays of dtype {arr.dtype} cannot go into a state file (object or "
                             "structured dtype)")
        if arr.nbytes <= INLINE_ARRAY_BYTES:
            return {"$": "array", "dtype": arr.dtype.str, "shape": list(arr.shape),
                    "b64": base64.b64encode(np.ascontiguousarray(arr).tobytes()).decode("ascii")}
        key = f"a{len(self.arrays)}"
        self.arrays[key] = arr
        return {"$": "array", "npz": key}

    def __call__(self, obj: Any, path: str) -> Any:  # noqa: C901  (one branch per kind, in one place)
        t = type(obj)
        if obj is None or t is bool or t is str:
            return obj
        if t is int:
            return obj
        if t is float:
            if math.isfinite(obj):
                return obj
            # NaN and infinities by their bits (a NaN's payload included), so the float comes back exactly
            return {"$": "float", "bits": struct.pack("<d", obj).hex()}
        if t is bytes:
            return {"$": "bytes", "b64": base64.b64encode(obj).decode("ascii")}
        if t is tuple:
            return {"$": "tuple", "items": [self(v, f"{path}[{i}]") for i, v in enumerate(obj)]}
        if t is frozenset:
            return {"$": "frozenset", "items": [self(v, f"{path}{{}}") for v in obj]}
        if isinstance(obj, np.generic) and t.__module__ == "numpy":
            if obj.dtype.hasobject:
                raise StateError(f"{path}: a numpy object scalar cannot go into a state file")
            return {"$": "scalar", "dtype": obj.dtype.str, "b64": base64.b64encode(obj.tobytes()).decode("ascii")}
        if isinstance(obj, np.dtype):
            if obj.hasobject or obj.fields is not None:
                raise StateError(f"{path}: dtype {obj} cannot go into a state file")
            return {"$": "dtype", "str": obj.str}
        if id(obj) in self.memo:
            return {"$": "ref", "id": self.memo[id(obj)]}
        if t is list:
            node = self._remember(obj, {"$": "list", "items": None})
            node["items"] = [self(v, f"{path}[{i}]") for i, v in enumerate(obj)]
            return node
        if t is dict:
            if all(type(k) is str for k in obj) and "$" not in obj:
                return self._str_dict(obj, path)
            node = self._remember(obj, {"$": "dict", "items": None})
            node["items"] = [[self(k, f"{path}{{key}}"), self(v, f"{path}[{k!r}]")] for k, v in obj.items()]
            return node
        if t is set:
            node = self._remember(obj, {"$": "set", "items": None})
            node["items"] = [self(v, f"{path}{{}}") for v in obj]
            return node
        if t is collections.deque:
            node = self._remember(obj, {"$": "deque", "maxlen": obj.maxlen, "items": None})
            node["items"] = [self(v, f"{path}[{i}]") for i, v in enumerate(obj)]
            return node
        if t is np.ndarray:
            return self._remember(obj, self.array_node(obj, path))
        if t is pyarray.array:
            node = self.array_node(np.frombuffer(obj, dtype=np.dtype(obj.typecode)).copy(), path)
            return self._remember(obj, {**node, "as": "array.array", "typecode": obj.typecode})
        if t is bytearray:
            node = self.array_node(np.frombuffer(obj, dtype=np.uint8).copy(), path)
            return self._remember(obj, {**node, "as": "bytearray"})
        if t is np.random.Generator:
            bg = obj.bit_generator
            name = type(bg).__name__
            if _BIT_GENERATORS.get(name) is not type(bg):
                raise StateError(f"{path}: numpy bit generator {name} cannot go into a state file")
            node = self._remember(obj, {"$": "generator", "bit_generator": name, "state": None})
            node["state"] = self(bg.state, f"{path}.bit_generator.state")
            return node
        if isinstance(obj, type) or callable(obj) and not hasattr(obj, "__dict__"):
            raise StateError(f"{path}: {obj!r} (a {t.__name__}) cannot go into a state file: only data and "
                             "allow-listed components can")
        if not is_state_class(t):
            raise StateError(
                f"{path}: a {_name(t)} cannot go into a state file: its class is not allow-listed (a component "
                "registers it in its registry of ibrl.core.registry, or through an entry point; a helper object "
                "is decorated with @ibrl.core.state_io.state_class; a cache of a foreign object is dropped in "
                "__getstate__)")
        if isinstance(obj, tuple):  # a NamedTuple
            node = self._remember(obj, {"$": "namedtuple", "class": _name(t), "items": None})
            node["items"] = [self(v, f"{path}[{i}]") for i, v in enumerate(obj)]
            return node
        getstate = getattr(t, "__getstate__", None)
        if getstate is not None and getstate is not getattr(object, "__getstate__", None):
            state = obj.__getstate__()
        elif hasattr(obj, "__dict__"):
            state = obj.__dict__
        else:
            raise StateError(f"{path}: a {_name(t)} has neither __getstate__ nor __dict__")
        node = self._remember(obj, {"$": "object", "class": _name(t), "state": None})
        node["state"] = self(state, f"{path}")
        return node

    def _str_dict(self, obj: dict, path: str) -> dict:
        # str keys: a JSON object of the values ("map"), remembered like any dict
        node_id = len(self.memo)
        self.memo[id(obj)] = node_id
        self.keep.append(obj)
        items = {k: self(v, f"{path}.{k}" if k.isidentifier() else f"{path}[{k!r}]") for k, v in obj.items()}
        return {"$": "dict", "id": node_id, "map": items}


def encode(tree: Any, root: str = "state") -> tuple[Any, dict[str, np.ndarray]]:
    """``(document, arrays)``: ``tree`` as JSON-able data and the arrays it refers to by name.

    ``root`` names the tree in error messages (``"agent"`` gives paths like
    ``agent.metric._index``).  Raises :class:`StateError` naming the path of
    the first value a state file cannot hold.
    """
    enc = _Encoder()
    return enc(tree, root), enc.arrays


# ---------------------------------------------------------------- decoding
class _Decoder:
    def __init__(self, arrays: Callable[[str], np.ndarray], where: str):
        self.arrays = arrays
        self.where = where
        self.memo: dict[int, Any] = {}

    def fail(self, msg: str) -> ChainFormatError:
        return ChainFormatError(f"{self.where}: {msg}")

    def _keep(self, node: dict, obj: Any) -> Any:
        if "id" in node:
            self.memo[node["id"]] = obj
        return obj

    def array(self, node: dict) -> np.ndarray:
        if "npz" in node:
            return self.arrays(node["npz"])
        try:
            dtype = np.dtype(node["dtype"])
            if dtype.hasobject:
                raise self.fail(f"array of dtype {dtype} refused")
            raw = base64.b64decode(node["b64"], validate=True)
            return np.frombuffer(raw, dtype=dtype).reshape(node["shape"]).copy()
        except ChainFormatError:
            raise
        except Exception as exc:
            raise self.fail(f"bad inline array: {exc}") from None

    def __call__(self, node: Any) -> Any:  # noqa: C901
        if node is None or isinstance(node, (bool, int, float, str)):
            return node
        if isinstance(node, list):  # a JSON list only appears inside tagged nodes
            raise self.fail("a bare list in the document")
        if not isinstance(node, dict):
            raise self.fail(f"unexpected {type(node).__name__} in the document")
        tag = node.get("$")
        if tag is None:
            raise self.fail("a JSON object without a '$' tag")
        if tag == "ref":
            try:
                return self.memo[node["id"]]
            except (KeyError, TypeError):
                raise self.fail(f"reference to an unknown object {node.get('id')!r}") from None
        if tag == "float":
            raw = bytes.fromhex(str(node.get("bits")))
            if len(raw) != 8:
                raise self.fail("bad float node")
            return struct.unpack("<d", raw)[0]
        if tag == "bytes":
            return base64.b64decode(node["b64"], validate=True)
        if tag == "tuple":
            return tuple(self(v) for v in self._items(node))
        if tag == "frozenset":
            return frozenset(self(v) for v in self._items(node))
        if tag == "list":
            out = self._keep(node, [])
            out.extend(self(v) for v in self._items(node))
            return out
        if tag == "dict":
            out = self._keep(node, {})
            if "map" in node:
                if not isinstance(node["map"], dict):
                    raise self.fail("bad dict node")
                for k, v in node["map"].items():
                    out[k] = self(v)
            else:
                for pair in self._items(node):
                    if not (isinstance(pair, list) and len(pair) == 2):
                        raise self.fail("bad dict item")
                    out[self(pair[0])] = self(pair[1])
            return out
        if tag == "set":
            out = self._keep(node, set())
            out.update(self(v) for v in self._items(node))
            return out
        if tag == "deque":
            out = self._keep(node, collections.deque(maxlen=node.get("maxlen")))
            out.extend(self(v) for v in self._items(node))
            return out
        if tag == "array":
            arr = self.array(node)
            kind = node.get("as")
            if kind == "array.array":
                return self._keep(node, pyarray.array(node["typecode"], arr.tobytes()))
            if kind == "bytearray":
                return self._keep(node, bytearray(arr.tobytes()))
            return self._keep(node, arr)
        if tag == "scalar":
            dtype = np.dtype(node["dtype"])
            if dtype.hasobject:
                raise self.fail("object scalar refused")
            return np.frombuffer(base64.b64decode(node["b64"], validate=True), dtype=dtype)[0]
        if tag == "dtype":
            dtype = np.dtype(node["str"])
            if dtype.hasobject:
                raise self.fail("object dtype refused")
            return dtype
        if tag == "generator":
            cls = _BIT_GENERATORS.get(node.get("bit_generator"))
            if cls is None:
                raise self.fail(f"unknown bit generator {node.get('bit_generator')!r}")
            bg = cls()
            gen = self._keep(node, np.random.Generator(bg))
            try:
                bg.state = self(node["state"])
            except (TypeError, ValueError, KeyError) as exc:
                raise self.fail(f"bad {cls.__name__} state: {exc}") from None
            return gen
        if tag in ("object", "namedtuple"):
            cls = _resolve(str(node.get("class")))
            if cls is None:
                raise self.fail(f"refused to build a {node.get('class')!r}: not a class ibrl state files may hold "
                                "(only allow-listed ibrl components and data classes are built on load)")
            if tag == "namedtuple":
                return self._keep(node, cls(*(self(v) for v in self._items(node))))
            obj = self._keep(node, cls.__new__(cls))
            state = self(node.get("state"))
            setstate = getattr(cls, "__setstate__", None)
            if setstate is not None:
                obj.__setstate__(state)
            elif isinstance(state, dict):
                obj.__dict__.update(state)
            else:
                raise self.fail(f"the state of a {node['class']} is not a dict")
            return obj
        return self._bad(node)

    def _items(self, node: dict) -> list:
        items = node.get("items")
        if not isinstance(items, list):
            raise self.fail(f"bad {node.get('$')} node")
        return items

    def _bad(self, node: dict):
        raise self.fail(f"unknown node {str(node)[:80]!r}")


def decode(document: Any, arrays: Callable[[str], np.ndarray] | dict[str, np.ndarray], where: str = "state") -> Any:
    """The tree :func:`encode` gave ``document`` and ``arrays`` for.

    ``arrays`` maps the names the document refers to (a dict, or a callable
    raising ``KeyError``).  ``where`` (the file) prefixes error messages.
    Raises :class:`~ibrl.core.errors.ChainFormatError` if the document is
    malformed or names a class outside the allow-list (nothing of it is
    built then).
    """
    lookup = arrays.__getitem__ if isinstance(arrays, dict) else arrays

    def get(name: str) -> np.ndarray:
        try:
            return lookup(name)
        except KeyError:
            raise ChainFormatError(f"{where}: the document refers to a missing array {name!r}") from None

    try:
        return _Decoder(get, where)(document)
    except ChainFormatError:
        raise
    except RecursionError:
        raise ChainFormatError(f"{where}: the state document is nested too deeply") from None
    except Exception as exc:  # a forged document an allow-listed class's __setstate__ chokes on, a bad field
        raise ChainFormatError(f"{where}: malformed state document ({type(exc).__name__}: {exc})") from None
