"""Config nodes from signatures (:func:`node_for`), and one per entry-point plugin.

:func:`node_for` turns a constructor's signature into a structured-config
node; :mod:`ibrl.experiment.schema` uses it for the built-in parts, and
this module for the plugins.

For every name a third-party package registers in the entry-point groups of
:data:`ibrl.core.registry.REGISTRIES` (``ibrl.metrics``, ``ibrl.updates``,
``ibrl.policies``, ``ibrl.selectors``, ``ibrl.estimators``, ``ibrl.agents``,
``ibrl.behaviours``, ``ibrl.envs``), this stores a node ``<group>/<name>``
whose ``_target_`` is the plugin's object and whose fields are its
constructor's parameters with their defaults (read with :mod:`inspect`).
So ``ibrl metric=<name> metric.<param>=...`` works without any YAML;
selectors and estimators land in the agent (``ibrl agent=instance
estimator=<name> agent.estimator.<param>=...``), and a behaviour is stored
as ``schema/layer/<name>``, as the built-in layers, for an arbiter preset to
place (``- /schema/layer/<name>@layers.<name>``).  A plugin that fails to
import is reported with a warning naming it and skipped; the others still
work.
"""

from __future__ import annotations

import collections.abc
import dataclasses
import inspect
import logging
import typing
import warnings
from typing import Any, List, Optional

from hydra.core.config_store import ConfigStore
from omegaconf import MISSING

from ibrl.core.errors import PluginLoadError
from ibrl.core.registry import REGISTRIES, Registry

log = logging.getLogger(__name__)

#: config group -> registry (every kind of component)
GROUPS: dict[str, Registry] = REGISTRIES

#: where a plugin's node is stored, when not ``<group>/<name>`` at the group's own key: (group, package)
PLACES: dict[str, tuple[str, str | None]] = {"selector": ("selector", "agent.selector"),
                                             "estimator": ("estimator", "agent.estimator"),
                                             "layer": ("schema/layer", None)}

#: parameters supplied at run time, never config fields
RUNTIME_PARAMS = {"observation_space", "action_space", "seed", "self", "render_mode"}

_SIMPLE = (bool, int, float, str)


@dataclasses.dataclass(frozen=True)
class Part:
    """A part named by dotted path, with defaults for some of its parameters (nested parts allowed)."""

    target: str
    defaults: dict = dataclasses.field(default_factory=dict)

    def __init__(self, target: str, **defaults: Any):
        object.__setattr__(self, "target", target)
        object.__setattr__(self, "defaults", defaults)


_SEQUENCES = (list, tuple, collections.abc.Sequence)


def _field_type(annotation: Any, default: Any) -> Any:
    """An OmegaConf-friendly type for a parameter: simple types, lists of them (a sequence of one
    simple type, e.g. ``tuple[float, float]``), other lists as ``List[Any]``, each optionally
    Optional; ``Any`` for everything else (unions of several types, mappings, objects)."""
    if annotation in _SIMPLE:
        return Optional[annotation] if default is None else annotation
    args = typing.get_args(annotation)
    if typing.get_origin(annotation) in _SEQUENCES:
        items = {a for a in args if a is not Ellipsis}
        item = items.pop() if len(items) == 1 and next(iter(items)) in _SIMPLE else Any
        return Optional[List[item]] if default is None else List[item]
    if args and type(None) in args:
        rest = [a for a in args if a is not type(None)]
        if len(rest) == 1:
            inner = _field_type(rest[0], 0)
            if inner is not Any:
                return Optional[inner]
    return Any


def _plain(value: Any) -> Any:
    """``value`` with tuples as lists and dataclasses as dicts, all the way down (what a config can hold)."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: _plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    return value


def _overrides_node(annotation: Any) -> Any:
    """For a ``None`` default whose annotation names a dataclass with ``from_config`` (the Khepera's
    ``RoomLayout``): a node typed from that dataclass's fields, each Optional with default ``None``,
    so each field can be set (and is type-checked) on the command line; else None.

    ``None`` means "keep the base value": ``from_config`` merges the non-null fields over its base
    (for the Khepera, the room ``env.room`` names), so ``env.layout.light=[850,420]`` moves only the
    lamp of whichever room is chosen.
    """
    for arg in typing.get_args(annotation) or (annotation,):
        if isinstance(arg, type) and dataclasses.is_dataclass(arg) and callable(getattr(arg, "from_config", None)):
            hints = typing.get_type_hints(arg)
            fields = [(f.name, _field_type(hints.get(f.name), None), dataclasses.field(default=None))
                      for f in dataclasses.fields(arg)]
            return dataclasses.make_dataclass(f"Node_{arg.__name__}", fields)
    return None


def target_of(obj: Any) -> str:
    return f"{obj.__module__}.{obj.__qualname__}"


def _resolve(obj: Any) -> tuple[Any, str, dict]:
    if isinstance(obj, Part):
        from hydra.utils import get_object

        return get_object(obj.target), obj.target, obj.defaults
    if isinstance(obj, str):
        from hydra.utils import get_object

        return get_object(obj), obj, {}
    return obj, target_of(obj), {}


def value_field(value: Any) -> dataclasses.Field:
    """A dataclass field defaulting to ``value`` (a fresh copy each time for lists and dicts)."""
    if isinstance(value, (list, dict)):
        return dataclasses.field(default_factory=lambda v=value: _plain(v))
    return dataclasses.field(default=value)


def node_for(obj: Any, group: str, name: str, skip: set[str] | frozenset = frozenset()) -> Any:
    """A dataclass schema for ``obj``'s constructor: ``_target_`` plus one field per parameter.

    ``obj`` is a class or factory, its dotted path, or a :class:`Part`
    (whose defaults replace the signature's; a nested ``Part`` becomes a
    nested node).  Parameters supplied at run time (spaces, seed,
    ``render_mode``), those in ``skip`` and those whose default is an object
    a config cannot hold are left out; a parameter without a default is
    ``???`` (required).  Fields are typed from the annotations where they
    are simple (``bool``, ``int``, ``float``, ``str``, optionally None),
    ``Any`` otherwise.
    """
    obj, target, overrides = _resolve(obj)
    func = obj.__init__ if inspect.isclass(obj) else obj
    try:
        hints = typing.get_type_hints(func)
    except Exception:
        hints = {}
    fields = [("_target_", str, dataclasses.field(default=target))]
    for p in inspect.signature(func).parameters.values():
        if p.name in RUNTIME_PARAMS or p.name in skip or p.kind in (p.VAR_POSITIONAL, p.VAR_KEYWORD):
            continue
        if p.name in overrides:
            value = overrides[p.name]
            if isinstance(value, Part):
                nested = node_for(value, group, f"{name}_{p.name}")
                fields.append((p.name, nested, dataclasses.field(default_factory=nested)))
            else:
                fields.append((p.name, Any, value_field(value)))
            continue
        default = p.default
        if default is p.empty:
            fields.append((p.name, _field_type(hints.get(p.name), None), dataclasses.field(default=MISSING)))
            continue
        if default is None:
            layout_node = _overrides_node(hints.get(p.name))
            if layout_node is not None:
                fields.append((p.name, layout_node, dataclasses.field(default_factory=layout_node)))
                continue
        default = _plain(default)
        if isinstance(default, list):
            fields.append((p.name, _field_type(hints.get(p.name), default) if hints.get(p.name) else Any,
                           value_field(default)))
        elif isinstance(default, dict):
            fields.append((p.name, Any, value_field(default)))
        elif default is None or isinstance(default, _SIMPLE):
            fields.append((p.name, _field_type(hints.get(p.name), default), dataclasses.field(default=default)))
        # other defaults (objects) cannot be written in a config: leave them to the constructor
    return dataclasses.make_dataclass(f"Node_{group}_{name}".replace("-", "_").replace("/", "_"), fields)


#: make_env's own options, on every env node beside ``_target_`` and ``id`` (the rest are the env constructor's)
MAKE_ENV_OPTIONS = ("max_episode_steps", "action_repeat")


def make_env_fields(horizon: tuple | None = None) -> list:
    """The node fields of :data:`MAKE_ENV_OPTIONS`: ``horizon`` (a ``max_episode_steps`` field; default None) and ``action_repeat`` (1)."""
    return [horizon or ("max_episode_steps", Optional[int], dataclasses.field(default=None)),
            ("action_repeat", int, dataclasses.field(default=1))]


def plugin_env_node(name: str, obj: Any = None) -> Any:
    """The node of an env plugin: :func:`ibrl.experiment.build.make_env` with the plugin's name as ``id``.

    ``max_episode_steps`` and ``action_repeat`` as on every env node (make_env
    passes the first on or wraps a TimeLimit, and holds each action for the
    second), so an experiment preset that sets them composes with a plugin
    env too; then the
    parameters of the plugin's constructor ``obj`` (``env.length=7``), as for
    the built-in envs.
    """
    fields = [("_target_", str, dataclasses.field(default="ibrl.experiment.build.make_env")),
              ("id", str, dataclasses.field(default=name))] + make_env_fields()
    if obj is not None:
        own = dataclasses.fields(node_for(obj, "env", name))
        fields += [(f.name, f.type, f) for f in own if f.name not in ("_target_", "id", *MAKE_ENV_OPTIONS)]
    return dataclasses.make_dataclass(f"Plugin_env_{name}".replace("-", "_"), fields)


_warned: set[str] = set()


def _warn_once(message: str) -> None:
    """Warn about a broken plugin once per process (registration runs on importing ``ibrl.conf`` and in
    ``main``; Hydra resets the warning filters in between, so Python's own de-duplication does not apply)."""
    if message not in _warned:
        _warned.add(message)
        warnings.warn(message, RuntimeWarning, stacklevel=3)


def register_plugin_nodes() -> dict[str, list[str]]:
    """Store a node for every discovered plugin; returns ``{group: [names stored]}``."""
    cs = ConfigStore.instance()
    stored: dict[str, list[str]] = {}
    for group, registry in GROUPS.items():
        for name in registry.plugin_names():
            try:
                obj = registry.get(name)
                node = plugin_env_node(name, obj) if group == "env" else node_for(obj, group, name)
            except PluginLoadError as exc:
                _warn_once(f"ibrl: skipping {exc}")
                continue
            except Exception as exc:  # a plugin whose signature cannot be read
                _warn_once(f"ibrl: skipping {registry.kind} plugin {name!r}: {type(exc).__name__}: {exc}")
                continue
            if group == "env":
                # env plugins register a gymnasium id under their own name
                import gymnasium

                if name not in gymnasium.registry:
                    gymnasium.register(id=name, entry_point=target_of(obj).replace(f".{obj.__qualname__}",
                                                                                    f":{obj.__qualname__}"))
            where, package = PLACES.get(group, (group, None))
            cs.store(group=where, name=name, node=node, package=package, provider="ibrl-plugin")
            stored.setdefault(group, []).append(name)
    return stored
