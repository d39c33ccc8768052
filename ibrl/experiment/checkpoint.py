"""Run checkpoints: one atomic, checksummed, versioned file per run (``checkpoint.ckpt``).

The payload (a pickle inside :func:`ibrl.core.persistence.save_pickle`'s
container) holds everything a run needs to continue exactly where it
stopped:

* ``config``: the run's resolved config (a plain dict);
* ``agent``: the agent with its chain, metric state and policy RNG;
* ``env``: the training env (wrappers included) with its ``np_random``
  state and, mid-episode, the robot's pose; if the env cannot be pickled,
  ``env`` is ``None`` and ``env_rng_state`` holds its generator's state: the
  run then resumes at a fresh episode (documented, not bit-exact);
* ``arbiter``: the layers and their activation counts;
* ``state``: the :class:`~ibrl.experiment.training.RunState` (step and
  episode counters, the episode in progress, the log rows written so far,
  accumulated wall time).

Only load checkpoints you trust: the payload is a pickle.
"""

from __future__ import annotations

import logging
import pickle
from pathlib import Path
from typing import Any

import ibrl
from ibrl.core.persistence import load_pickle, save_pickle

KIND = "ibrl-run-checkpoint"
FILENAME = "checkpoint.ckpt"

log = logging.getLogger(__name__)


def save_checkpoint(path: Path, *, config: dict, agent: Any, env: Any, arbiter: Any, state: Any) -> None:
    """Write the checkpoint atomically (the previous one stays intact until the rename)."""
    payload = {"config": config, "agent": agent, "env": env, "arbiter": arbiter, "state": state, "env_rng_state": None}
    meta = {"step": int(state.step), "episode": int(state.episode), "ibrl_version": ibrl.__version__}
    try:
        save_pickle(path, payload, kind=KIND, meta=meta)
        return
    except (pickle.PicklingError, TypeError, AttributeError) as exc:  # e.g. an env holding a simulator handle
        try:
            pickle.dumps(env, protocol=pickle.HIGHEST_PROTOCOL)
        except Exception:
            pass
        else:
            raise  # the env was not the problem
        log.warning("env cannot be pickled (%s: %s); the checkpoint keeps its RNG state only and a resumed run "
                    "starts a fresh episode", type(exc).__name__, exc)
    rng = getattr(getattr(env, "unwrapped", env), "np_random", None)
    payload["env"] = None
    payload["env_rng_state"] = None if rng is None else rng.bit_generator.state
    save_pickle(path, payload, kind=KIND, meta=meta)


def load_checkpoint(path: Path) -> tuple[dict, dict]:
    """``(payload, meta)``; raises :class:`~ibrl.core.errors.ChainFormatError` naming the file if it is not valid."""
    return load_pickle(path, kind=KIND)
