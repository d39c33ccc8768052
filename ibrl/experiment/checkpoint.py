"""Run checkpoints: one atomic, checksummed, versioned file per run (``checkpoint.ckpt``).

The file is a state file (:func:`ibrl.core.persistence.save_state`: a JSON
document and ``.npz`` arrays, never a pickle, safe to load) holding what a
run needs to continue exactly where it stopped:

* ``config``: the run's resolved config (a plain dict);
* ``agent``: the agent with its chain, metric state and policy RNG;
* ``arbiter``: the layers and their activation counts;
* ``state``: the :class:`~ibrl.experiment.training.RunState` (step and
  episode counters, the episode in progress, the log rows written so far,
  accumulated wall time);
* ``env``: the training env's *dynamic* state (:func:`env_state`), never
  the env itself: on resume the env is rebuilt from ``config`` and this
  state restored into it (:func:`restore_env`).

Size: the agent's memory (the chain's arrays, as :func:`save_chain` writes
them, plus what its metric and update rule keep) and a few KiB of JSON; an
env's model (a parsed ``.POMDP`` file, the Khepera room) is never stored.

The env's dynamic state, layer by layer from the outermost wrapper in:

* a layer whose class defines ``get_dynamic_state() -> state tree`` and
  ``set_dynamic_state(state)`` (the Khepera room, the ``.POMDP`` env, and
  the envs rebuilt by replaying their episode, :mod:`ibrl.envs.replay`:
  POPGym's tasks, bsuite's memory chain, MiniGrid, highway-env) gives
  that, and holds the layers beneath it too (none of them is stored): its
  facts stay in its module;
* any other layer (gymnasium's wrappers, a plain-data env such as the
  classic-control ones) gives its attributes, less what its constructor
  built (the wrapped env, the spec, the constructor's kwargs), if they are
  all data a state file can hold;
* if one layer holds something else (a simulator handle), the env cannot
  be restored exactly: the checkpoint keeps only its ``np_random`` state,
  and a resumed run starts a fresh episode with that generator (a warning
  says so, once per run).

The action space's generator (the loop seeds it) travels in every case.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import ibrl
from ibrl.core import state_io
from ibrl.core.persistence import load_state, save_state

KIND = "ibrl-run-checkpoint"
FILENAME = "checkpoint.ckpt"

#: attributes a layer's constructor builds (rebuilt from the config, never stored)
CONSTRUCTION_ATTRS = frozenset({"env", "spec", "_cached_spec", "_saved_kwargs"})

log = logging.getLogger(__name__)


def _layers(env: Any) -> list:
    layers = [env]
    while hasattr(layers[-1], "env") and layers[-1] is not getattr(layers[-1], "unwrapped", layers[-1]):
        layers.append(layers[-1].env)
    return layers


def _defines(layer: Any, name: str) -> bool:
    return callable(getattr(type(layer), name, None))


def _space_rngs(env: Any) -> dict:
    return {name: getattr(getattr(env, name, None), "_np_random", None) for name in ("action_space",
                                                                                     "observation_space")}


def env_state(env: Any) -> dict:
    """The dynamic state of ``env`` (wrappers included) as a state tree; see the module docstring.

    Returns ``{"exact": True, "layers": [...], "spaces": {...}}``, or, when
    a layer holds something a state file cannot, ``{"exact": False,
    "np_random": <generator or None>, "why": <the first obstacle>, "spaces": {...}}``.
    """
    layers = []
    for layer in _layers(env):
        if _defines(layer, "get_dynamic_state") and _defines(layer, "set_dynamic_state"):
            layers.append({"kind": "dynamic", "class": type(layer).__name__, "state": layer.get_dynamic_state()})
            break  # it holds the layers beneath it (a replay rebuilds them)
        attrs = {k: v for k, v in vars(layer).items() if k not in CONSTRUCTION_ATTRS}
        try:
            state_io.encode(attrs, f"env.{type(layer).__name__}")
        except state_io.StateError as exc:
            return {"exact": False, "np_random": getattr(env.unwrapped, "_np_random", None), "why": str(exc),
                    "spaces": _space_rngs(env)}
        layers.append({"kind": "attributes", "class": type(layer).__name__, "state": attrs})
    return {"exact": True, "layers": layers, "spaces": _space_rngs(env)}


def restore_env(env: Any, state: dict) -> bool:
    """Restore :func:`env_state`'s ``state`` into ``env`` (freshly built from the run's config).

    Returns whether the env was restored exactly (``False``: only its
    ``np_random``; the caller starts a fresh episode).

    Raises
    ------
    ChainFormatError
        If ``env``'s wrapper layers are not those the state was taken from.
    """
    from ibrl.core.errors import ChainFormatError

    if state["exact"]:
        layers = _layers(env)
        stored = [entry["class"] for entry in state["layers"]]
        names = [type(layer).__name__ for layer in layers[:len(stored)]]
        holds_rest = bool(state["layers"]) and state["layers"][-1]["kind"] == "dynamic"
        if names != stored or (len(layers) != len(stored) and not holds_rest):
            names = [type(layer).__name__ for layer in layers]
            raise ChainFormatError(f"the checkpoint's env has the layers {stored}, the rebuilt env {names}")
        for layer, entry in zip(layers, state["layers"]):
            if entry["kind"] == "dynamic":
                layer.set_dynamic_state(entry["state"])
            else:
                vars(layer).update(entry["state"])
    elif state["np_random"] is not None:
        env.unwrapped.np_random = state["np_random"]
    for name, rng in state["spaces"].items():
        space = getattr(env, name, None)
        if rng is not None and space is not None:
            space._np_random = rng
    return bool(state["exact"])


def save_checkpoint(path: Path, *, config: dict, agent: Any, env: Any, arbiter: Any, state: Any) -> None:
    """Write the checkpoint atomically (the previous one stays intact until the rename).

    Raises
    ------
    StateError
        Naming the attribute, if the agent, the arbiter or the run state holds
        something a state file cannot (nothing is written then).
    """
    env_part = env_state(env)
    if not env_part["exact"] and not getattr(env, "_ibrl_warned_inexact", False):
        log.warning("the env cannot be checkpointed exactly (%s); the checkpoint keeps its RNG state only and a "
                    "resumed run starts a fresh episode", env_part["why"])
        try:
            env._ibrl_warned_inexact = True  # once per env, not at every checkpoint
        except AttributeError:
            pass
    payload = {"config": config, "agent": agent, "arbiter": arbiter, "state": state, "env": env_part}
    meta = {"step": int(state.step), "episode": int(state.episode), "ibrl_version": ibrl.__version__}
    save_state(path, payload, kind=KIND, meta=meta, root="checkpoint")


def load_checkpoint(path: Path) -> tuple[dict, dict]:
    """``(payload, meta)``; raises :class:`~ibrl.core.errors.ChainFormatError` naming the file if it is not valid.

    Loading never runs code from the file (see :mod:`ibrl.core.state_io`);
    checkpoints written by an older ibrl (pickles, format version 1) are
    refused unread.
    """
    return load_state(path, kind=KIND)
