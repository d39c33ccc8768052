"""The room the Khepera robot lives in: walls, boxes, the lamp, starts, regions.

Units are millimetres; the origin is the room's south-west (lower-left)
corner, x grows east and y grows north.  A :class:`RoomLayout` holds only
plain floats and tuples so it can come straight from a Hydra/YAML config
(``RoomLayout(**cfg)``; lists are turned into tuples) and is validated at
construction: every problem raises :class:`ibrl.core.errors.ConfigError`
naming the offending part.

Orientation indices (the compass) are ``0 = east, 1 = north, 2 = west,
3 = south``; heading in radians is ``orientation * pi / 2``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping

import numpy as np

from ibrl.core.errors import ConfigError

#: The Khepera's base: a 55 mm disc; a forward action moves half a diameter.
ROBOT_DIAMETER = 55.0
ROBOT_RADIUS = ROBOT_DIAMETER / 2.0
FORWARD_STEP = ROBOT_DIAMETER / 2.0
#: Unit vectors of the four compass orientations (east, north, west, south).
ORIENTATION_VECTORS = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]])
ORIENTATION_NAMES = ("east", "north", "west", "south")

Box = tuple[float, float, float, float]  # (x_min, y_min, x_max, y_max)
Pose = tuple[float, float, float]  # (x, y, orientation index)


def box_distance(box: Box, x: float, y: float) -> float:
    """Euclidean distance from point (x, y) to the rectangle ``box`` (0 inside)."""
    x0, y0, x1, y1 = box
    dx = max(x0 - x, 0.0, x - x1)
    dy = max(y0 - y, 0.0, y - y1)
    return math.hypot(dx, dy)


def heading_to_orientation(heading: float) -> int:
    """Snap a heading in radians to the nearest compass orientation index."""
    return int(round(float(heading) / (math.pi / 2.0))) % 4


@dataclass(frozen=True)
class RoomLayout:
    """A rectangular room ``width`` x ``height`` (mm) with axis-aligned boxes.

    ``boxes``: obstacles as ``(x_min, y_min, x_max, y_max)``, inside the room
    (they may touch the walls).  ``light``: the lamp's ``(x, y)``, a point in
    free space.  ``starts``: the evaluation starts as ``(x, y, orientation)``
    with ``orientation`` a compass index (0 east, 1 north, 2 west, 3 south).
    ``region_x_splits`` (two x values) and ``region_y_splits`` (one y value)
    cut the room into the 3 x 2 grid of regions; ``None`` means equal parts.
    Region index = column + 3 * row, column 0 at the west wall, row 0 at the
    south wall.
    """

    width: float = 1000.0
    height: float = 600.0
    boxes: tuple[Box, ...] = ()
    light: tuple[float, float] = (500.0, 300.0)
    starts: tuple[Pose, ...] = ((100.0, 100.0, 0),)
    region_x_splits: tuple[float, float] | None = None
    region_y_splits: tuple[float] | None = None
    robot_radius: float = field(default=ROBOT_RADIUS)

    def __post_init__(self) -> None:
        # Normalise config containers (lists, OmegaConf ListConfig) to tuples of floats.
        set_ = object.__setattr__
        set_(self, "width", _number(self.width, "width"))
        set_(self, "height", _number(self.height, "height"))
        set_(self, "robot_radius", _number(self.robot_radius, "robot_radius"))
        set_(self, "boxes", tuple(_floats(b, 4, f"boxes[{i}]") for i, b in enumerate(_seq(self.boxes, "boxes"))))
        set_(self, "light", _floats(self.light, 2, "light"))
        starts = []
        for i, s in enumerate(_seq(self.starts, "starts")):
            x, y, o = _floats(s, 3, f"starts[{i}]")
            if o != int(o) or not 0 <= o <= 3:
                raise ConfigError(f"starts[{i}]: orientation must be a compass index 0..3 (0 east, 1 north, 2 west, 3 south), got {s[2]!r}")
            starts.append((x, y, int(o)))
        set_(self, "starts", tuple(starts))
        if self.region_x_splits is not None:
            set_(self, "region_x_splits", _floats(self.region_x_splits, 2, "region_x_splits"))
        if self.region_y_splits is not None:
            set_(self, "region_y_splits", _floats(self.region_y_splits, 1, "region_y_splits"))
        self._validate()

    # ------------------------------------------------------------------ checks
    def _validate(self) -> None:
        r = self.robot_radius
        if not r > 0:
            raise ConfigError(f"robot_radius must be positive, got {r}")
        if not (self.width > 2 * r and self.height > 2 * r):
            raise ConfigError(
                f"room is empty or degenerate: {self.width} x {self.height} mm cannot hold a robot of diameter {2 * r} mm"
            )
        for i, (x0, y0, x1, y1) in enumerate(self.boxes):
            if not (x0 < x1 and y0 < y1):
                raise ConfigError(f"boxes[{i}] = {self.boxes[i]} is degenerate: need x_min < x_max and y_min < y_max")
            if x0 < 0 or y0 < 0 or x1 > self.width or y1 > self.height:
                raise ConfigError(f"boxes[{i}] = {self.boxes[i]} lies outside the room 0..{self.width} x 0..{self.height}")
        lx, ly = self.light
        if not (0 < lx < self.width and 0 < ly < self.height):
            raise ConfigError(f"light {self.light} is outside the room 0..{self.width} x 0..{self.height}")
        for i, b in enumerate(self.boxes):
            if box_distance(b, lx, ly) == 0.0:
                raise ConfigError(f"light {self.light} is inside obstacle boxes[{i}] = {b}")
        if not self.starts:
            raise ConfigError("starts is empty: give at least one evaluation start (x, y, orientation)")
        for i, (x, y, _) in enumerate(self.starts):
            problem = self.pose_problem(x, y)
            if problem:
                raise ConfigError(f"starts[{i}] = {self.starts[i]}: {problem}")
        xs, ys = self.x_splits, self.y_splits
        if not 0 < xs[0] < xs[1] < self.width:
            raise ConfigError(f"region_x_splits {xs} must be increasing and strictly inside 0..{self.width}")
        if not 0 < ys[0] < self.height:
            raise ConfigError(f"region_y_splits {ys} must lie strictly inside 0..{self.height}")

    def pose_problem(self, x: float, y: float, margin: float = 0.0) -> str | None:
        """Why a robot centred at (x, y) does not fit, or ``None`` if it does."""
        r = self.robot_radius + margin
        if not (math.isfinite(x) and math.isfinite(y)):
            return f"position ({x}, {y}) is not finite"
        if not (r <= x <= self.width - r and r <= y <= self.height - r):
            return (
                f"robot at ({x}, {y}) is not inside the room: its centre must stay within "
                f"{r:g}..{self.width - r:g} x {r:g}..{self.height - r:g} mm"
            )
        for i, b in enumerate(self.boxes):
            if box_distance(b, x, y) < r:
                return f"robot at ({x}, {y}) overlaps obstacle boxes[{i}] = {b}"
        return None

    # --------------------------------------------------------------- geometry
    @property
    def x_splits(self) -> tuple[float, float]:
        return self.region_x_splits if self.region_x_splits is not None else (self.width / 3.0, 2.0 * self.width / 3.0)

    @property
    def y_splits(self) -> tuple[float]:
        return self.region_y_splits if self.region_y_splits is not None else (self.height / 2.0,)

    def region_of(self, x: float, y: float) -> int:
        """Region index (0..5) of point (x, y): column + 3 * row."""
        xs, ys = self.x_splits, self.y_splits
        return int(x >= xs[0]) + int(x >= xs[1]) + 3 * int(y >= ys[0])

    def wall_segments(self) -> np.ndarray:
        """The four inner wall faces as an array (4, 2, 2) of segment end points."""
        w, h = self.width, self.height
        return np.array([[(0, 0), (w, 0)], [(w, 0), (w, h)], [(w, h), (0, h)], [(0, h), (0, 0)]], dtype=float)

    def box_segments(self) -> np.ndarray:
        """The edges of every box as an array (4 * n_boxes, 2, 2)."""
        segs = []
        for x0, y0, x1, y1 in self.boxes:
            segs += [[(x0, y0), (x1, y0)], [(x1, y0), (x1, y1)], [(x1, y1), (x0, y1)], [(x0, y1), (x0, y0)]]
        return np.array(segs, dtype=float).reshape(-1, 2, 2)

    def boxes_on_segment(self, a: tuple[float, float], b: tuple[float, float]) -> list[int]:
        """Indices of the boxes the straight segment from ``a`` to ``b`` passes through (touching counts).

        Exact (Liang-Barsky clipping of the segment against each rectangle).
        """
        (ax, ay), (bx, by) = a, b
        dx, dy = bx - ax, by - ay
        hits = []
        for i, (x0, y0, x1, y1) in enumerate(self.boxes):
            lo, hi = 0.0, 1.0
            for p, q in ((-dx, ax - x0), (dx, x1 - ax), (-dy, ay - y0), (dy, y1 - ay)):
                if p == 0.0:
                    if q < 0.0:
                        lo, hi = 1.0, 0.0  # parallel to this side and outside it
                        break
                    continue
                t = q / p
                if p < 0.0:
                    lo = max(lo, t)
                else:
                    hi = min(hi, t)
            if lo <= hi:
                hits.append(i)
        return hits

    def clearance(self, x: float, y: float) -> float:
        """Distance from (x, y) to the nearest wall or box surface."""
        d = min(x, y, self.width - x, self.height - y)
        for b in self.boxes:
            d = min(d, box_distance(b, x, y))
        return d

    @classmethod
    def named(cls, name: str) -> RoomLayout:
        """The shipped room called ``name`` (one of :data:`ROOMS`)."""
        try:
            return ROOMS[name]()
        except (KeyError, TypeError):
            raise ConfigError(f"unknown room {name!r}; the shipped rooms are {sorted(ROOMS)}") from None

    @classmethod
    def from_config(cls, cfg: RoomLayout | Mapping[str, Any] | None, room: str = "paper") -> RoomLayout:
        """A layout from ``None`` (the shipped ``room``), a layout, or a mapping of fields.

        A mapping's fields replace the ``room``'s; a field given as ``None``
        keeps the room's value, so ``{"light": (850, 300)}`` is the room with
        its lamp moved.
        """
        if cfg is None:
            return cls.named(room)
        if isinstance(cfg, RoomLayout):
            return cfg
        if isinstance(cfg, Mapping) or hasattr(cfg, "items"):
            base = cls.named(room)
            fields = {f: getattr(base, f) for f in base.__dataclass_fields__}
            given = {str(k): v for k, v in dict(cfg.items()).items()}
            unknown = sorted(set(given) - set(fields))
            if unknown:
                raise ConfigError(f"unknown layout field(s) {unknown}; a layout has {sorted(fields)}")
            fields.update({k: v for k, v in given.items() if v is not None})
            return cls(**fields)
        raise ConfigError(f"layout must be a RoomLayout, a mapping of its fields or None, got {type(cfg).__name__}")


def paper_layout() -> RoomLayout:
    """The room of the paper experiment, the default (its derivation: the Khepera tutorial).

    1000 x 600 mm, the lamp at (850, 300) in the east third; a pillar in the
    middle of the room between the lamp and the west-side start, and two
    stubs from the north and south walls.  Starts 700-776 mm from the lamp:
    the south-west and north-west corners facing east, and the middle of the
    west side facing west (away from the lamp), whose straight line to the
    lamp the pillar blocks.
    """
    return RoomLayout(
        width=1000.0,
        height=600.0,
        boxes=(
            (420.0, 220.0, 500.0, 380.0),  # pillar between the west-side start and the lamp
            (620.0, 440.0, 700.0, 600.0),  # stub from the north wall
            (620.0, 0.0, 700.0, 160.0),  # stub from the south wall
        ),
        light=(850.0, 300.0),
        starts=((100.0, 100.0, 0), (100.0, 500.0, 0), (150.0, 300.0, 2)),
    )


def shadow_layout() -> RoomLayout:
    """The hard room: its west third in shadow, so it is exploration-bound at the paper's budget.

    1000 x 600 mm, the lamp near the north-east corner at (880, 480), four
    boxes between it and the three evaluation starts: the south-west corner
    facing east, the north-west corner facing east, and the middle of the
    west side facing west (away from the lamp).  The pillar shades the west
    third (no pose in start 1's region gets any light) and the shortest
    paths to the lamp run 12-26 of their 36-44 steps in the dark.
    """
    return RoomLayout(
        width=1000.0,
        height=600.0,
        boxes=(
            (250.0, 150.0, 330.0, 450.0),  # tall pillar in the west third
            (480.0, 400.0, 600.0, 600.0),  # stub from the north wall
            (520.0, 0.0, 600.0, 220.0),  # stub from the south wall
            (720.0, 250.0, 800.0, 330.0),  # small box south-west of the lamp
        ),
        light=(880.0, 480.0),
        starts=((80.0, 80.0, 0), (80.0, 520.0, 0), (130.0, 270.0, 2)),
    )


#: The shipped rooms by name (``env.room=<name>``).
ROOMS: dict[str, Callable[[], RoomLayout]] = {"paper": paper_layout, "shadow": shadow_layout}


def default_layout() -> RoomLayout:
    """The default room, ``"paper"`` (:func:`paper_layout`)."""
    return paper_layout()


# ---------------------------------------------------------------- helpers
def _seq(value: Any, where: str) -> list:
    if isinstance(value, (str, bytes)) or not hasattr(value, "__iter__"):
        raise ConfigError(f"{where} must be a sequence, got {value!r}")
    return list(value)


def _number(value: Any, where: str) -> float:
    try:
        out = float(value)
    except (TypeError, ValueError):
        raise ConfigError(f"{where} must be a number, got {value!r}") from None
    if not math.isfinite(out):
        raise ConfigError(f"{where} must be finite, got {value!r}")
    return out


def _floats(value: Any, n: int, where: str) -> tuple[float, ...]:
    items = _seq(value, where)
    if len(items) != n:
        raise ConfigError(f"{where} must have {n} numbers, got {value!r}")
    return tuple(_number(v, where) for v in items)
