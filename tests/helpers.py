"""Small hand-made problems with hidden state, and a tiny valid .POMDP text, shared by the tests."""

from __future__ import annotations

import collections

import gymnasium as gym
import numpy as np

from ibrl.core import mark_global_features


class CueCorridor(gym.Env):
    """A cue at the start, an aliased junction after it.

    Observation ``(place, signal)``: at the start ``place = 0`` and
    ``signal`` is the cue (1 = left, 2 = right); at the junction ``place =
    1`` and ``signal = 0`` whatever the cue was, so the junction is
    perceptually aliased.  From the start any action leads to the junction
    (reward 0); at the junction action 0 goes left, 1 goes right, reward 1
    if it agrees with the cue and 0 otherwise, and the episode ends.  An
    agent without memory succeeds half the time at best.  ``place`` is
    marked as the global feature.
    """

    def __init__(self):
        self.observation_space = mark_global_features(gym.spaces.MultiDiscrete([2, 3]), (0,))
        self.action_space = gym.spaces.Discrete(2)
        self._cue = 1
        self._at_start = True

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self._cue = int(self.np_random.integers(1, 3))
        self._at_start = True
        return np.array([0, self._cue]), {"cue": self._cue}

    def step(self, action):
        if self._at_start:
            self._at_start = False
            return np.array([1, 0]), 0.0, False, False, {"cue": self._cue}
        correct = (int(action) == 0) == (self._cue == 1)
        return np.array([1, 0]), float(correct), True, False, {"cue": self._cue}


class PositionOnlyObservation(gym.ObservationWrapper):
    """An env's observation cut to the coordinates ``keep`` (a Box): CartPole's positions without their velocities."""

    def __init__(self, env, keep=(0, 2)):
        super().__init__(env)
        self._keep = list(keep)
        low, high = env.observation_space.low[self._keep], env.observation_space.high[self._keep]
        self.observation_space = gym.spaces.Box(low, high, dtype=np.float32)

    def observation(self, obs):
        return obs[self._keep]


def position_only_cartpole():
    """CartPole-v1 cut at 200 steps, the velocities hidden (POPGym's PositionOnlyCartPoleEasy without popgym)."""
    return PositionOnlyObservation(gym.make("CartPole-v1", max_episode_steps=200))


def run_episodes(agent, env, n_episodes: int, seed: int = 0, actions: list | None = None) -> list[float]:
    """Run ``n_episodes`` with ``agent`` on ``env`` (reset with ``seed + episode``); returns the episode returns.

    ``info`` goes to the agent at every step, as the run loop passes it; the
    actions played are appended to ``actions`` when a list is given.
    """
    returns = []
    for episode in range(n_episodes):
        obs, info = env.reset(seed=seed + episode)
        action = agent.begin_episode(obs, info)
        total, done = 0.0, False
        while not done:
            if actions is not None:
                actions.append(action)
            obs, reward, terminated, truncated, info = env.step(action)
            total += reward
            done = terminated or truncated
            action = agent.step(obs, reward, terminated, truncated, info=info)
        returns.append(total)
    return returns


# The checker's own generators: small alphabets, so histories repeat.
from ibrl.core.check import CheckSettings  # noqa: E402
from ibrl.core.check import _feed as feed  # noqa: E402


def random_stream(rng, n_steps: int, n_features: int, n_actions: int, alphabet: int, episode_every: int = 50):
    """(action or None, features, reward) triples with small alphabets, so histories repeat."""
    settings = CheckSettings(n_features=n_features, n_actions=n_actions, alphabet=alphabet)
    return settings.stream(rng, n_steps, episode_every)


#: A valid two-state, two-action .POMDP (a tiger without the tiger's rewards), which the
#: parser and config tests break one line at a time; line numbers matter to them.
TINY_POMDP = """\
discount: 0.95
values: reward
states: left right
actions: listen open
observations: hl hr

T: listen identity
T: open uniform
O: listen
0.85 0.15
0.15 0.85
O: open uniform
R: listen : * : * : * -1.0
"""


def same(a, b) -> bool:
    """Equal types and values, bit for bit: floats, arrays and numpy scalars as bytes, generators by state, containers item by item."""
    if type(a) is not type(b):
        return False
    if isinstance(a, float):
        return np.float64(a).tobytes() == np.float64(b).tobytes()
    if isinstance(a, np.ndarray):
        return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()
    if isinstance(a, np.generic):
        return a.dtype == b.dtype and a.tobytes() == b.tobytes()
    if isinstance(a, np.random.Generator):
        return a.bit_generator.state == b.bit_generator.state
    if isinstance(a, dict):
        return list(a) == list(b) and all(same(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple, collections.deque)):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b))
    return a == b


def through_a_file(tree, tmp_path):
    """``tree`` saved as a state file and loaded back (what a checkpoint does to it)."""
    from ibrl.core.persistence import load_state, save_state

    save_state(tmp_path / "state", tree, kind="test")
    return load_state(tmp_path / "state", kind="test")[0]


# ------------------------------------------------------------ values recorded on another machine
#: set in the subprocess :func:`on_recording_kernels` starts
ON_RECORDING_KERNELS = "IBRL_TEST_ON_RECORDING_KERNELS"


def recording_kernels_env() -> dict[str, str] | None:
    """The environment that gives the numeric kernels the values in ``tests/data`` were recorded with; None: not here.

    Those values were written on x86-64 machines with AVX2 and no AVX-512.
    Bit for bit holds on one kind of CPU only: the estimators' dot products
    are OpenBLAS calls, whose kernel OpenBLAS picks for the CPU (Haswell on
    those machines, SkylakeX on an AVX-512 one), and numpy's ``exp`` and
    ``einsum`` take SIMD paths that change with AVX-512, so a Q value may
    differ in its last bit, and then a tie may break the other way.  Pinning
    OpenBLAS's kernel and turning numpy's AVX-512 paths off gives the
    recording machines' results on any x86-64 CPU with AVX2 and FMA.
    """
    import platform

    from numpy._core import _multiarray_umath as umath

    found = umath.__cpu_features__
    if platform.machine() not in ("x86_64", "AMD64") or not (found.get("AVX2") and found.get("FMA3")):
        return None
    avx512 = [name for name in umath.__cpu_dispatch__ if name.startswith("AVX512") or name == "X86_V4"]
    return {"OPENBLAS_CORETYPE": "Haswell", "NPY_DISABLE_CPU_FEATURES": " ".join(avx512), ON_RECORDING_KERNELS: "1"}


def on_recording_kernels(request) -> bool:
    """Whether this test's body should run here: True in a process on the recording kernels; else the test runs again in one.

    Outside such a process, runs this test in a subprocess with
    :func:`recording_kernels_env` (skips where the CPU cannot give those
    kernels), fails with its output if it fails, and returns False: the
    caller returns, the subprocess having checked its body.
    """
    import os
    import subprocess
    import sys

    import pytest

    if os.environ.get(ON_RECORDING_KERNELS):
        return True
    pinned = recording_kernels_env()
    if pinned is None:
        pytest.skip("the recorded values need an x86-64 CPU with AVX2 and FMA (the recording machines' kernels)")
    proc = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-p", "no:xdist",
                           request.node.nodeid], cwd=request.config.rootpath, env={**os.environ, **pinned},
                          capture_output=True, text=True, check=False)
    assert proc.returncode == 0, f"on the recording kernels ({pinned}):\n{proc.stdout[-4000:]}\n{proc.stderr[-2000:]}"
    return False
