"""Action selection from action values, each with its own seeded generator."""

from __future__ import annotations

import math

import numpy as np

from ibrl.core.errors import ConfigError
from ibrl.core.params import Params


def _interface(rng: np.random.Generator):
    """``(next_uint32, next_double, state)`` of ``rng``'s bit generator: its C functions, called directly.

    Through the bit generator's cffi interface (cffi comes with pymunk, a
    dependency), else its ctypes one (slower to call, the same functions).
    """
    bit_generator = rng.bit_generator
    try:
        c = bit_generator.cffi
        return c.next_uint32, c.next_double, c.state
    except ImportError:  # pragma: no cover - cffi is installed with pymunk
        c = bit_generator.ctypes
        return c.next_uint32, c.next_double, c.state_address


def draw_uniform(rng: np.random.Generator) -> float:
    """``rng.random()``: the same value and generator state (numpy's ``random()`` is the bit generator's ``next_double``)."""
    _, next_double, state = _interface(rng)
    return next_double(state)


def draw_below(rng: np.random.Generator, n: int) -> int:
    """``int(rng.integers(n))``: the same value, leaving ``rng`` in the same state, at a fraction of the cost.

    For bounds below ``2**32`` numpy's ``Generator.integers`` applies
    Lemire's rejection method to the bit generator's 32-bit outputs; this
    calls that same ``next_uint32`` and applies the same rule, without
    ``integers``' array handling (which costs more than the draw; a policy
    draws on every tie).  ``tests/test_policies.py`` checks it (and
    :func:`draw_uniform`) against numpy on every bit generator numpy
    ships, interleaved with other draws.  ``n`` >= 1.
    """
    if n == 1:
        return 0  # integers(1) draws nothing
    if n > 0xFFFFFFFF:
        return int(rng.integers(n))
    next_uint32, _, state = _interface(rng)
    m = next_uint32(state) * n
    leftover = m & 0xFFFFFFFF
    if leftover < n:
        threshold = (0xFFFFFFFF - (n - 1)) % n
        while leftover < threshold:
            m = next_uint32(state) * n
            leftover = m & 0xFFFFFFFF
    return m >> 32


class _SeededPolicy(Params):
    def seed(self, seed: int | None) -> None:
        """Reset the generator (``None``: fresh entropy)."""
        self._rng = np.random.default_rng(seed)

    @property
    def rng(self) -> np.random.Generator:
        try:
            return self._rng
        except AttributeError:
            self.seed(None)  # unseeded until an agent seeds it; agents always do
            return self._rng

    def get_state(self) -> dict:
        return self.rng.bit_generator.state

    def set_state(self, state: dict) -> None:
        self.rng.bit_generator.state = state

    def greedy_action(self, q: np.ndarray) -> int:
        """A maximiser of ``q``; ties broken uniformly by the generator."""
        values = q.tolist()  # a handful of actions: plain Python beats numpy calls here
        top = max(values)
        tied = values.count(top)
        if tied == 1:
            return values.index(top)
        if tied == len(values):  # all tied (e.g. a fresh memory): the same draw as from the list of all actions
            return draw_below(self.rng, tied)
        best = [a for a, v in enumerate(values) if v == top]
        return best[draw_below(self.rng, len(best))]


class EpsilonGreedy(_SeededPolicy):
    """Greedy, except with probability ``epsilon`` a uniformly random action (the paper: 0.1)."""

    def __init__(self, epsilon: float = 0.1):
        self.epsilon = epsilon

    def validate(self) -> None:
        if not 0.0 <= float(self.epsilon) <= 1.0:
            raise ConfigError(f"policy: epsilon must be in [0, 1], got {self.epsilon}")

    def select(self, q: np.ndarray, greedy: bool = False, context=None) -> int:
        """ε-greedy on ``q``; ``context`` is not used."""
        if not greedy and self.epsilon:
            rng = self.rng
            if draw_uniform(rng) < self.epsilon:
                return draw_below(rng, q.shape[0])
        return self.greedy_action(q)


class Softmax(_SeededPolicy):
    """Boltzmann exploration: ``P(a) ∝ exp(Q(a) / temperature)``."""

    def __init__(self, temperature: float = 1.0):
        self.temperature = temperature

    def validate(self) -> None:
        if not (float(self.temperature) > 0 and math.isfinite(float(self.temperature))):
            raise ConfigError(f"policy: temperature must be a positive number, got {self.temperature}")

    def select(self, q: np.ndarray, greedy: bool = False, context=None) -> int:
        """A draw from the Boltzmann distribution of ``q``; ``context`` is not used."""
        if greedy:
            return self.greedy_action(q)
        z = (q - q.max()) / float(self.temperature)
        p = np.exp(z)
        p /= p.sum()
        return int(self.rng.choice(q.shape[0], p=p))
