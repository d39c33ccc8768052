"""The Khepera's hand-written behaviours for the subsumption arbiter: reflex avoidance and phototaxis.

A behaviour has a ``name`` and ``propose(obs, info) -> int | None`` (``None``
= abstain).  These two read the raw Khepera readings the environment puts in
``info`` -- ``info["proximity"]`` (8 IR proximities, 0..1023, higher =
nearer) and ``info["light"]`` (8 ambient light readings, inverted: ~500
dark, ~50 bright); their defaults are the env's sensor indices and action
codes (:data:`~ibrl.envs.khepera.FORWARD`, ...).  Sensor indices follow the
Khepera::

    0 +90 (left)  1 +45  2 +10  3 -10  4 -45  5 -90 (right)  6 back-right  7 back-left

Constructor arguments are stored unchanged (scikit-learn style) so Hydra can
build them from ``_target_`` and ``get_params`` can list them.
"""

from __future__ import annotations

from typing import Any, Sequence

from ibrl.core.errors import ConfigError
from ibrl.core.params import Params
from ibrl.core.sums import sequential_sum
from ibrl.envs.khepera.env import FORWARD, TURN_LEFT, TURN_RIGHT


def _reading(info: dict, key: str, n: int) -> list[float] | None:
    values = info.get(key) if isinstance(info, dict) else None
    if values is None:
        return None
    values = [float(v) for v in values]
    if len(values) < n:
        raise ConfigError(f"info[{key!r}] has {len(values)} readings, the behaviour needs sensor indices up to {n - 1}")
    return values


class ReflexAvoidance(Params):
    """Turn away when the next forward step would hit a wall or a box.

    Fires when a front sensor reaches its ``threshold`` (one number for all
    of ``front_sensors``, or one per sensor) or a side sensor reaches
    ``side_threshold``; proposes ``right_action`` when the ``left_sensors``
    see more (sum of proximities) than the ``right_sensors``, else
    ``left_action`` (ties turn left).  Abstains otherwise, and when ``info``
    has no ``"proximity"``.

    The defaults are calibrated on the Khepera light room's sensors
    (proximity ``1023 * (1 - d/50)**2`` over a +-30 degree cone): the +-10
    degree sensors fire at 60 (an obstacle within ~38 mm), the +-45 degree
    sensors at 450 (~17 mm), so that no step of up to 1.2 forward steps
    (33 mm) can touch anything the disc is heading into, including box
    corners met by the side of the disc; the +-90 degree sensors fire at 900
    (~3 mm), for motor noise drifting the robot into a wall it runs along.
    Turning in place never collides: the base is round.
    """

    def __init__(
        self,
        threshold: float | Sequence[float] = (450.0, 60.0, 60.0, 450.0),
        front_sensors: Sequence[int] = (1, 2, 3, 4),
        left_sensors: Sequence[int] = (0, 1, 2),
        right_sensors: Sequence[int] = (3, 4, 5),
        side_threshold: float | None = 900.0,
        side_sensors: Sequence[int] = (0, 5),
        forward_action: int = FORWARD,
        right_action: int = TURN_RIGHT,
        left_action: int = TURN_LEFT,
        name: str = "reflex",
    ):
        self.threshold = threshold
        self.front_sensors = front_sensors
        self.left_sensors = left_sensors
        self.right_sensors = right_sensors
        self.side_threshold = side_threshold
        self.side_sensors = side_sensors
        self.forward_action = forward_action
        self.right_action = right_action
        self.left_action = left_action
        self.name = name
        # Derived, validated copies; the public attributes stay as given.
        front = tuple(int(i) for i in front_sensors)
        if isinstance(threshold, (int, float)):
            limits = (float(threshold),) * len(front)
        else:
            limits = tuple(float(t) for t in threshold)
            if len(limits) != len(front):
                raise ConfigError(f"threshold has {len(limits)} values but front_sensors has {len(front)} sensors")
        checks = list(zip(front, limits))
        if side_threshold is not None:
            checks += [(int(i), float(side_threshold)) for i in side_sensors]
        self._checks = tuple(checks)
        self._left = tuple(int(i) for i in left_sensors)
        self._right = tuple(int(i) for i in right_sensors)
        self._n = 1 + max([i for i, _ in checks] + list(self._left) + list(self._right), default=0)

    def fires(self, proximity: Sequence[float]) -> bool:
        """Whether the readings say a forward step would hit something."""
        return any(proximity[i] >= limit for i, limit in self._checks)

    def propose(self, obs: Any, info: dict) -> int | None:
        prox = _reading(info, "proximity", self._n)
        if prox is None or not self.fires(prox):
            return None
        left = sequential_sum(prox[i] for i in self._left)
        right = sequential_sum(prox[i] for i in self._right)
        return self.right_action if left > right else self.left_action


class Phototaxis(Params):
    """A hand-coded light follower (an engineered baseline).

    Reads ``info["light"]`` (inverted: lower = brighter).  Goes forward when
    a ``front_sensors`` reading is within ``tolerance`` of the brightest of
    all sensors, or when every sensor is darker than ``dark_level`` (no
    light seen: wander straight); otherwise turns towards the side of the
    brightest sensor (``left_sensors`` -> ``left_action``, anything else ->
    ``right_action``).  After ``max_turns`` turns in a row it goes forward
    once anyway (``None``: never), which breaks the left-right dithering a
    lamp seen past an obstacle edge causes; that counter is its only state.
    Abstains when ``info`` has no ``"light"``.  Pair it with
    :class:`ReflexAvoidance` above it in the arbiter.
    """

    def __init__(
        self,
        name: str = "phototaxis",
        front_sensors: Sequence[int] = (2, 3),
        left_sensors: Sequence[int] = (0, 1, 7),
        tolerance: float = 1.0,
        dark_level: float = 499.0,
        max_turns: int | None = 3,
        forward_action: int = FORWARD,
        right_action: int = TURN_RIGHT,
        left_action: int = TURN_LEFT,
    ):
        self.name = name
        self.front_sensors = front_sensors
        self.left_sensors = left_sensors
        self.tolerance = tolerance
        self.dark_level = dark_level
        self.max_turns = max_turns
        self.forward_action = forward_action
        self.right_action = right_action
        self.left_action = left_action
        self._front = tuple(int(i) for i in front_sensors)
        self._left = frozenset(int(i) for i in left_sensors)
        self._n = 1 + max(list(self._front) + list(self._left), default=0)
        self._turns = 0  # consecutive turns proposed: the only state, to break left-right dithering

    def propose(self, obs: Any, info: dict) -> int | None:
        light = _reading(info, "light", self._n)
        if light is None:
            return None
        brightest = min(range(len(light)), key=light.__getitem__)
        best = light[brightest]
        stuck = self.max_turns is not None and self._turns >= self.max_turns
        if stuck or best >= self.dark_level or min(light[i] for i in self._front) <= best + self.tolerance:
            self._turns = 0
            return self.forward_action
        self._turns += 1
        return self.left_action if brightest in self._left else self.right_action
