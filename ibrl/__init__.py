"""ibrl: instance-based reinforcement learning under partial observability.

An agent keeps its experience as a time-ordered chain of instances and
recognises its situation by matching recent history against that chain
(McCallum's Nearest Sequence Memory; Ribeiro & Hemerly's Weighted
Nearest-Neighbour Matching).  See ``docs/`` for concepts and tutorials.

The training API, loaded on first use (so ``import ibrl.core`` stays numpy-only)::

    ibrl.train(agent, env, steps, *, arbiter=None, eval_env=None, callbacks=(), seed=None, ...)
    ibrl.evaluate(agent, env, episodes, *, arbiter=None, seed=0, max_steps=None, starts=True)
    ibrl.load_agent(path), ibrl.load_run(run_dir)

The gymnasium ids ``ibrl/KheperaLight-v0``, ``ibrl/Tiger-v0``, ... are
registered by :mod:`ibrl.envs`.  ``import ibrl`` does not import gymnasium
itself: it registers the ids at once if gymnasium is already imported, and
otherwise as soon as gymnasium is (a one-shot import hook), so
``import ibrl; gymnasium.make("ibrl/Tiger-v0")`` works either way.
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.util
import sys

__version__ = "0.1.0"

#: public name -> module that defines it (imported on first access)
_LAZY = {
    "train": "ibrl.experiment.api",
    "evaluate": "ibrl.experiment.api",
    "load_agent": "ibrl.experiment.api",
    "load_run": "ibrl.experiment.api",
    "TrainResult": "ibrl.experiment.api",
    "LoadedRun": "ibrl.experiment.api",
    "Evaluation": "ibrl.experiment.evaluation",
    "Callback": "ibrl.experiment.callbacks",
    "EarlyStopping": "ibrl.experiment.callbacks",
    "BestAgentCheckpoint": "ibrl.experiment.callbacks",
    "ProgressBar": "ibrl.experiment.callbacks",
    "TensorBoard": "ibrl.experiment.tensorboard",
}

__all__ = ["__version__", *_LAZY]


def __getattr__(name: str):
    if name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    if name in ("envs", "core", "agents", "metrics", "experiment"):
        return importlib.import_module(f"ibrl.{name}")
    raise AttributeError(f"module 'ibrl' has no attribute {name!r}")


def __dir__():
    return sorted([*globals(), *_LAZY])


class _RegisterEnvsWithGymnasium(importlib.abc.MetaPathFinder):
    """Imports :mod:`ibrl.envs` (which registers the ids) right after gymnasium's own import finishes."""

    def find_spec(self, name, path=None, target=None):
        if name != "gymnasium":
            return None
        if self in sys.meta_path:
            sys.meta_path.remove(self)  # one shot; also keeps find_spec below from finding us again
        spec = importlib.util.find_spec(name)
        if spec is None or spec.loader is None:
            return spec
        exec_module = spec.loader.exec_module

        def exec_then_register(module):
            exec_module(module)
            importlib.import_module("ibrl.envs")

        spec.loader.exec_module = exec_then_register
        return spec


if "gymnasium" in sys.modules:
    importlib.import_module("ibrl.envs")
elif not any(isinstance(f, _RegisterEnvsWithGymnasium) for f in sys.meta_path):
    sys.meta_path.insert(0, _RegisterEnvsWithGymnasium())
