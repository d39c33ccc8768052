"""The Khepera light room (``ibrl/KheperaLight-v0``), simulated with pymunk.

Modules, one idea each: :mod:`.layout` (the room as a validated dataclass),
:mod:`.physics` (pymunk motion), :mod:`.sensors` (IR proximity and light),
:mod:`.env` (the gymnasium env), :mod:`.render` (rgb_array frames),
:mod:`.plot` (Figure-2-style path plots), :mod:`.planning` (shortest action
sequences and the gamma-optimal policy through a room: oracle references),
:mod:`.behaviours` (the reflex avoidance and phototaxis layers, which know
the sensor indices and action codes), :mod:`.figures` (the evaluation
figures, registered for the env here).
"""

from ibrl.core.evaluation import register_env_figures

from ibrl.envs.khepera.behaviours import Phototaxis, ReflexAvoidance
from ibrl.envs.khepera.env import FORWARD, TURN_LEFT, TURN_RIGHT, KheperaLightEnv
from ibrl.envs.khepera.figures import KheperaFigures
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

register_env_figures(KheperaLightEnv, KheperaFigures)

__all__ = [
    "KheperaLightEnv",
    "KheperaFigures",
    "ReflexAvoidance",
    "Phototaxis",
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
