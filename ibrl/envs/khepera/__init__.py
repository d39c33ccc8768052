"""The Khepera light room (``ibrl/KheperaLight-v0``), simulated with pymunk.

Modules, one idea each: :mod:`.layout` (the room as a validated dataclass),
:mod:`.physics` (pymunk motion), :mod:`.sensors` (IR proximity and light),
:mod:`.env` (the gymnasium env), :mod:`.render` (rgb_array frames),
:mod:`.plot` (Figure-2-style path plots), :mod:`.planning` (shortest action
sequences and the gamma-optimal policy through a room: oracle references).
"""

from ibrl.envs.khepera.env import FORWARD, TURN_LEFT, TURN_RIGHT, KheperaLightEnv
from ibrl.envs.khepera.layout import (
    FORWARD_STEP,
    ORIENTATION_NAMES,
    ROBOT_DIAMETER,
    ROBOT_RADIUS,
    ROOMS,
    RoomLayout,
    default_layout,
    paper_layout,
    shadow_layout,
)
from ibrl.envs.khepera.plot import plot_paths
from ibrl.envs.khepera.sensors import BRIGHT, DARK, FRONT_SENSORS, SENSOR_ANGLES_DEG

__all__ = [
    "KheperaLightEnv",
    "RoomLayout",
    "default_layout",
    "paper_layout",
    "shadow_layout",
    "ROOMS",
    "plot_paths",
    "FORWARD",
    "TURN_RIGHT",
    "TURN_LEFT",
    "FORWARD_STEP",
    "ROBOT_DIAMETER",
    "ROBOT_RADIUS",
    "ORIENTATION_NAMES",
    "SENSOR_ANGLES_DEG",
    "FRONT_SENSORS",
    "DARK",
    "BRIGHT",
]
