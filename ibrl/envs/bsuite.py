"""``ibrl/BsuiteMemoryChain-v0``: bsuite's memory chain (``memory_len``, ``memory_size``) as a gymnasium env.

:class:`BsuiteMemoryChain` runs the ``bsuite`` package's own dm_env
environment, ``bsuite.environments.memory_chain.MemoryChain`` (bsuite 0.3.6),
and turns its float observation into integer features that hard-match metrics
compare exactly.  The two bsuite experiments are two settings of it:

- ``memory_len`` (bsuite's ``memory_len.load``): ``num_bits = 1``, the delay
  ``memory_length`` swept over 1-10, 12, 14, 17, 20, 25, 30-100 (step 10);
- ``memory_size`` (``memory_size.load``): ``memory_length = 2``, the number of
  context bits ``num_bits`` swept over 1-10, 12, 14, 17, 20, 25, 30, 40.

bsuite runs each setting for 10,000 episodes (``sweep.NUM_EPISODES``).

What bsuite's env does (``memory_chain.py``), with ``L = memory_length`` and
``n = num_bits``: at reset it draws ``n`` context bits (``binomial(1, 0.5)``)
and a query ``q`` in ``[0, n)`` from its ``RandomState``.  Its observation
is a float32 array of shape ``(1, n + 2)``: ``[1 - t / L, query, context]``,
where ``t`` is its time step, the query entry is ``q`` on the step with
``t = L - 1`` and 0 otherwise, and the context entries are ``2 * bit - 1``
(+1 / -1) at ``t = 0`` and 0 otherwise.  A step returns the observation of
the time step *before* it counts the step, so the reset and the first step
both show ``t = 0`` (the context twice).  An episode is ``L + 1`` steps: the
first ``L`` give reward 0 whatever the action; step ``L + 1`` (taken after
seeing the query) ends the episode with +1 if the action (``Discrete(2)``)
equals ``context[q]``, else -1.  So the decision needs the context seen
``L - 1`` observations earlier.

The mapping to this env's observation, ``MultiDiscrete([L + 1, n] + [3] * n)``,
is a bijection on what bsuite emits (lossless; :func:`decode_observation`
inverts it, exactly)::

    index   feature   value                           bsuite's entry
    0       time      t in 0..L                       1 - t / L  (obs[0, 0])
    1       query     q shown, else 0                 obs[0, 1]  (already an integer)
    2 + j   context   0: not shown, 1: bit 0, 2: bit 1  obs[0, 2 + j] = 0, -1, +1

``time`` is read back from bsuite's float (``round((1 - x) * L)``), so the
features are what the package shows, not a copy of its internals.  All
features are marked *global* except the context ones (what ``wnnm`` must
match exactly: time and query; what it counts: the context bits).

Reward and episode end are bsuite's (the last step ``terminated``; no
truncation; there is no horizon to set).  Stepping after the end raises
:class:`~ibrl.core.errors.ResetNeeded` (bsuite itself would start a new
episode silently).  ``info``: ``true_state`` = ``(steps taken, q,
*context bits)`` (the hidden state, for the ``pose_q`` oracle and the
neighbour-purity diagnostics), ``correct`` on the last step (the action
equalled ``context[q]``).

Seeding: ``reset(seed=s)`` builds a fresh ``MemoryChain(L, n, seed=s)``
and resets it, so the episode is exactly the one bsuite gives for that seed
(bsuite's constructor draws a context and query it then discards; the
reset's draws are the episode's); ``reset()`` continues its stream.  A seed
must be below 2**32 (numpy's ``RandomState``).

The evaluation figure ``accuracy`` (:class:`MemoryChainFigures`, registered
for this env) is the fraction of evaluation episodes answered correctly;
bsuite's score for a setting is whether the regret over its 10,000 training
episodes stays under 0.75 of a random agent's, which ibrl's greedy accuracy
does not measure.
"""

from __future__ import annotations

import math
import operator
from pathlib import Path
from typing import Any, Sequence

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ibrl.core.encoders import mark_global_features
from ibrl.core.errors import ConfigError, InvalidActionError, ObservationError, ResetNeeded
from ibrl.core.evaluation import EvalEpisode, register_env_figures
from ibrl.envs.replay import EpisodeRecord, ReplayedEpisode

__all__ = ["BsuiteMemoryChain", "MemoryChainFigures", "encode_observation", "decode_observation",
           "TIME", "QUERY", "CONTEXT"]

#: feature positions: time step, query, then the context bits from CONTEXT on
TIME, QUERY, CONTEXT = 0, 1, 2

# bsuite's context entry -> feature code, and back
_CONTEXT_CODE = {0.0: 0, -1.0: 1, 1.0: 2}
_CONTEXT_VALUE = np.array([0.0, -1.0, 1.0], dtype=np.float32)


def encode_observation(raw: np.ndarray, memory_length: int, num_bits: int) -> np.ndarray:
    """bsuite's ``(1, n + 2)`` float32 observation as this env's integer features (see the module docstring).

    Raises :class:`~ibrl.core.errors.ObservationError` if ``raw`` is not one
    bsuite's memory chain can emit for these settings.
    """
    raw = np.asarray(raw)
    if raw.shape != (1, num_bits + 2):
        raise ObservationError(f"bsuite memory chain observation: expected shape (1, {num_bits + 2}), got {raw.shape}")
    row = raw[0].astype(np.float64)
    t = int(round((1.0 - row[0]) * memory_length))
    q = row[1]
    codes = [_CONTEXT_CODE.get(float(v)) for v in row[2:]]
    if not 0 <= t <= memory_length or np.float32(1 - t / memory_length) != raw[0, 0] \
            or q != int(q) or not 0 <= q < num_bits or None in codes:
        raise ObservationError(f"bsuite memory chain observation {raw.tolist()} is not one of "
                               f"MemoryChain(memory_length={memory_length}, num_bits={num_bits})")
    return np.array([t, int(q), *codes], dtype=np.int64)


def decode_observation(features: Sequence[int], memory_length: int) -> np.ndarray:
    """The bsuite observation behind ``features`` (the inverse of :func:`encode_observation`, bit for bit)."""
    f = np.asarray(features, dtype=np.int64)
    raw = np.zeros((1, f.size), dtype=np.float32)
    raw[0, TIME] = 1 - int(f[TIME]) / memory_length  # bsuite's own expression, stored as float32 as it does
    raw[0, QUERY] = f[QUERY]
    raw[0, CONTEXT:] = _CONTEXT_VALUE[f[CONTEXT:]]
    return raw


def _positive_int(name: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ConfigError(f"env.{name} must be an integer >= 1, got {value!r}")
    return int(value)


class BsuiteMemoryChain(ReplayedEpisode, gym.Env):
    """bsuite's ``MemoryChain(memory_length, num_bits)`` with integer features (module docstring).

    ``memory_length`` is bsuite's delay ``L`` (an episode is ``L + 1``
    steps), ``num_bits`` its number of context bits.  The defaults are
    ``memory_len``'s setting with a delay of 10.
    """

    metadata = {"render_modes": []}

    def __init__(self, memory_length: int = 10, num_bits: int = 1):
        self.memory_length = _positive_int("memory_length", memory_length)
        self.num_bits = _positive_int("num_bits", num_bits)
        from bsuite.environments.memory_chain import MemoryChain  # here: `import ibrl` does not need bsuite

        self._make = lambda seed: MemoryChain(memory_length=self.memory_length, num_bits=self.num_bits, seed=seed)
        self.chain = self._make(None)
        self.observation_space = spaces.MultiDiscrete(
            [self.memory_length + 1, self.num_bits] + [3] * self.num_bits, dtype=np.int64)
        mark_global_features(self.observation_space, (TIME, QUERY))
        self.action_space = spaces.Discrete(2)
        self._steps = 0
        self._ready = False
        self._record = EpisodeRecord()

    def _true_state(self) -> tuple[int, ...]:
        # the episode's hidden draws, read from the package env (it keeps them as attributes only)
        return (self._steps, int(self.chain._query), *(int(b) for b in self.chain._context))

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if seed is not None and not 0 <= int(seed) < 2**32:
            raise ConfigError(f"bsuite memory chain: seed must be in [0, 2**32), got {seed}")
        self._record.begin(seed, options, self.episode_generators())
        super().reset(seed=seed)
        if seed is not None:
            self.chain = self._make(int(seed))
        timestep = self.chain.reset()
        self._steps = 0
        self._ready = True
        obs = encode_observation(timestep.observation, self.memory_length, self.num_bits)
        self._record.observe(obs)
        return obs, {"true_state": self._true_state()}

    def step(self, action):
        if isinstance(action, np.ndarray) and action.shape == ():
            action = action.item()
        try:
            a = operator.index(action)
        except TypeError:
            raise InvalidActionError(f"bsuite memory chain actions are 0 and 1, got {action!r}") from None
        if a not in (0, 1):
            raise InvalidActionError(f"bsuite memory chain actions are 0 and 1, got {a}")
        if not self._ready:
            raise ResetNeeded("call reset() before step() (and after the episode's last step)")
        timestep = self.chain.step(a)
        self._steps += 1
        terminated = bool(timestep.last())
        obs = encode_observation(timestep.observation, self.memory_length, self.num_bits)
        info: dict[str, Any] = {"true_state": self._true_state()}
        if terminated:
            self._ready = False
            info["correct"] = bool(timestep.reward > 0)
        self._record.act(a, obs)
        return obs, float(timestep.reward), terminated, False, info

    # --------------------------------------------------------------- resume
    def episode_generators(self):
        """The package env's own ``RandomState``, which draws the context and the query at each reset (bsuite's env is not plain data: a checkpoint replays the episode)."""
        return self.chain._rng.get_state()

    def set_episode_generators(self, generators) -> None:
        self.chain._rng.set_state(generators)


class MemoryChainFigures:
    """``accuracy``: the fraction of evaluation episodes that ended with the right answer (an EnvFigures hook)."""

    info_keys = ("correct",)

    def figures(self, env: Any, episodes: Sequence[EvalEpisode]) -> dict[str, float]:
        answered = [bool(ep.infos[-1].get("correct", False)) for ep in episodes]
        return {"accuracy": float(np.mean(answered)) if answered else math.nan}

    def plots(self, env: Any, episodes: Sequence[EvalEpisode], out_dir: Path, title: str) -> list[Path]:
        return []


register_env_figures(BsuiteMemoryChain, MemoryChainFigures)
