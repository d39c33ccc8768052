"""POPGym's tasks (Morad et al., ICLR 2023; package ``popgym``) as ``ibrl/POPGym-v0``, with ``Discrete`` actions.

``gymnasium.make("ibrl/POPGym-v0", task="RepeatPreviousEasy")`` (on the
command line ``ibrl env=popgym env.task=RepeatPreviousEasy``) builds
POPGym's own env class for the task and wraps it:

1. with ``previous_action=True``, ``popgym.wrappers.PreviousAction``: the
   observation becomes ``Tuple(obs, action)``, the action that led to it
   (``0``, or the lowest action, after a reset), exactly POPGym's
   convention (its baselines also add ``Antialias``'s "first step" flag,
   which ibrl does not need: the instance chain marks episode starts).
   Off by default: every instance of ibrl's chain already holds the action
   that led to it, and NSM matches it; the option is for metrics and
   baselines that do not look at actions (a hard match with actions
   switched off, ``tabular_q``).  The tasks that POPGym marks
   ``obs_requires_prev_action`` (:data:`NEEDS_PREVIOUS_ACTION`) are those
   whose observation means nothing without the action (Battleship's
   hit/miss, MineSweeper's count, the bandit's payout);
2. :class:`ibrl.envs.replay.EpisodeReplay` around those, so that a run
   checkpoint resumes a POPGym episode exactly although POPGym's decks and
   mazes cannot go into a state file: the checkpoint keeps the episode's
   start and actions, and resuming replays them.  The Labyrinths draw their
   mazes from Python's and numpy's global generators (mazelib's), so for
   them those are recorded too;
3. actions made ``Discrete`` (:func:`ibrl.envs.wrappers.discrete_actions`):
   Battleship's and MineSweeper's ``MultiDiscrete([n, n])`` board cell
   flattened row-major (cell ``(r, c)`` is action ``n * r + c``); the
   pendulums' ``Box(-2, 2)`` torque cut into ``action_levels`` evenly
   spaced values (default 5: -2, -1, 0, 1, 2);
4. with ``max_episode_steps``, gymnasium's ``TimeLimit``.  POPGym's
   episodes end by themselves (:data:`TASKS` gives each one's length), so
   the default is none.

``Tuple`` observations (Autoencode's ``(is_playing_phase, card)``, any task
with ``previous_action``) are flattened into features by ibrl's encoder
(:class:`ibrl.core.encoders.Encoder`), in order.

**Normalised return.** POPGym 1.0.7 scales every task's rewards so that
the undiscounted episode return is at most 1.0 (the best play) and, but for
Battleship (all misses: -64/52 on the Easy board), at least -1.0 (0.0 for the
cart-pole and pendulum tasks): RepeatFirst pays
``+-1/(cards - 1)`` per step, RepeatPrevious ``+-1/(cards - k)`` once ``k``
cards are out, Battleship ``1/hits_needed`` per hit and
``-1/(cells - hits_needed)`` per miss, and so on (each class's ``step``).
That return *is* POPGym's normalised return, the figure its paper
reports (as the max over training of the mean episode return, "MMER");
ibrl reports it for greedy evaluation episodes as
``normalised_return_mean`` (:class:`POPGymFigures`, equal to
``eval_return_mean`` when the episodes end by themselves; a shorter
``TimeLimit`` or ``eval.max_steps`` cuts it short of 1.0).

Needs the ``benchmarks`` extra (``pip install 'ibrl[benchmarks]'``: popgym,
and mazelib for the two Labyrinth tasks).  Importing this module does not
import popgym.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import gymnasium as gym

from ibrl.core.errors import ConfigError, UnknownNameError

__all__ = ["TASKS", "TIERS", "NEEDS_PREVIOUS_ACTION", "PopgymTask", "make_popgym_env", "task_names",
           "POPGymFigures", "DEFAULT_ACTION_LEVELS"]

TIERS = ("Easy", "Medium", "Hard")
DEFAULT_ACTION_LEVELS = 5


@dataclass(frozen=True)
class PopgymTask:
    """One POPGym task: its class in ``popgym.envs``, gymnasium id, family, tier and what it needs."""

    name: str  # the class name, e.g. "RepeatPreviousEasy" (ibrl's env.task)
    gym_id: str  # POPGym's registration id, e.g. "popgym-RepeatPreviousEasy-v0"
    family: str
    tier: str
    category: str  # POPGym's grouping: diagnostic, control, noisy, game, navigation
    discrete_observation: bool  # every observation feature an integer code (what hard-match metrics need)
    needs_mazelib: bool = False


# (family, the id's spelling when it differs, POPGym's category, discrete observation)
_FAMILIES = (
    ("Autoencode", None, "diagnostic", True),
    ("RepeatPrevious", None, "diagnostic", True),
    ("RepeatFirst", None, "diagnostic", True),
    ("CountRecall", None, "diagnostic", True),
    ("PositionOnlyCartPole", None, "control", False),
    ("PositionOnlyPendulum", None, "control", False),
    ("VelocityOnlyCartPole", "VelocityOnlyCartpole", "control", False),  # POPGym's ids spell it "Cartpole"
    ("NoisyPositionOnlyCartPole", None, "noisy", False),
    ("NoisyPositionOnlyPendulum", None, "noisy", False),
    ("MultiarmedBandit", None, "noisy", True),
    ("HigherLower", None, "game", True),
    ("Battleship", None, "game", True),
    ("Concentration", None, "game", True),
    ("MineSweeper", None, "game", True),
    ("LabyrinthEscape", None, "navigation", True),
    ("LabyrinthExplore", None, "navigation", True),
)

#: task name -> :class:`PopgymTask`, every task popgym 1.0.7 registers (16 families x 3 tiers)
TASKS: dict[str, PopgymTask] = {
    f"{family}{tier}": PopgymTask(f"{family}{tier}", f"popgym-{id_family or family}{tier}-v0", family, tier,
                                  category, discrete, needs_mazelib=category == "navigation")
    for family, id_family, category, discrete in _FAMILIES for tier in TIERS
}

#: families whose POPGym class sets ``obs_requires_prev_action`` (the observation needs the action to mean anything)
NEEDS_PREVIOUS_ACTION = frozenset({"MultiarmedBandit", "Battleship", "Concentration", "MineSweeper",
                                   "LabyrinthEscape", "LabyrinthExplore"})


def task_names(tier: str | None = None, discrete_observation: bool | None = None) -> list[str]:
    """The task names, optionally of one tier and/or with (or without) discrete observations."""
    return [name for name, task in TASKS.items()
            if (tier is None or task.tier == tier)
            and (discrete_observation is None or task.discrete_observation == discrete_observation)]


def _task(name: str) -> PopgymTask:
    task = TASKS.get(name)
    if task is None:
        by_id = {t.gym_id: t for t in TASKS.values()}
        task = by_id.get(name)
    if task is None:
        raise UnknownNameError(f"env.task={name!r} is not a POPGym task; the tasks are (tiers {', '.join(TIERS)}): "
                               + ", ".join(TASKS))
    return task


def _popgym_envs(task: PopgymTask) -> Any:
    try:
        import popgym.envs
    except ImportError as exc:
        raise ConfigError(f"env.task={task.name}: POPGym is not installed ({exc}); "
                          "pip install 'ibrl[benchmarks]' (or popgym)") from None
    if task.needs_mazelib and not popgym.envs.has_mazelib():
        raise ConfigError(f"env.task={task.name}: POPGym's Labyrinth tasks need mazelib; "
                          "pip install 'ibrl[benchmarks]' (or mazelib)")
    _register_figures()
    return popgym.envs


def make_popgym_env(task: str = "RepeatPreviousEasy", previous_action: bool = False,
                    action_levels: int = DEFAULT_ACTION_LEVELS, max_episode_steps: int | None = None) -> gym.Env:
    """POPGym's env for ``task`` with ``Discrete`` actions (see the module docstring for the wrappers).

    Parameters
    ----------
    task:
        A name of :data:`TASKS` (POPGym's class name, e.g.
        ``"RepeatFirstEasy"``; its gymnasium id is accepted too).
    previous_action:
        Append the previous action to the observation (POPGym's
        ``PreviousAction`` wrapper).
    action_levels:
        Actions a continuous (pendulum) torque is cut into; unused by the
        other tasks.
    max_episode_steps:
        A ``TimeLimit`` on top (``None``: the task's own episode end).

    Raises
    ------
    UnknownNameError
        If ``task`` is not a POPGym task (the message lists them all).
    ConfigError
        If popgym (or, for a Labyrinth, mazelib) is not installed, or an
        option is invalid.
    """
    spec = _task(task)
    envs = _popgym_envs(spec)
    env: gym.Env = getattr(envs, spec.name)()
    if previous_action:
        from popgym.wrappers import PreviousAction

        env = PreviousAction(env)
    from ibrl.envs.replay import EpisodeReplay

    env = EpisodeReplay(env, _maze_generators, _set_maze_generators) if spec.needs_mazelib else EpisodeReplay(env)
    from ibrl.envs.wrappers import discrete_actions

    env = discrete_actions(env, box_levels=action_levels)
    if max_episode_steps is not None:
        if isinstance(max_episode_steps, bool) or not isinstance(max_episode_steps, int) or max_episode_steps < 1:
            raise ConfigError(f"max_episode_steps must be an int >= 1, got {max_episode_steps!r}")
        env = gym.wrappers.TimeLimit(env, max_episode_steps=max_episode_steps)
    return env


def _maze_generators(env: gym.Env) -> dict:
    """A Labyrinth's generators: its ``np_random``, and the global ones mazelib draws its mazes from."""
    import random

    import numpy as np

    return {"np_random": env.unwrapped.np_random, "random": random.getstate(), "numpy": np.random.get_state()}


def _set_maze_generators(env: gym.Env, state: dict) -> None:
    import random

    import numpy as np

    env.unwrapped.np_random = state["np_random"]
    random.setstate(state["random"])
    np.random.set_state(state["numpy"])


class POPGymFigures:
    """Evaluation figures of a POPGym task: ``normalised_return_mean`` and the fraction of episodes at the maximum.

    POPGym scales each task's rewards so that the episode return is at most
    1.0 (the module docstring), so the normalised return of an episode is
    its undiscounted return.  ``solved_fraction`` counts the episodes whose
    return is within ``solved_tolerance`` of 1.0.
    """

    info_keys: tuple[str, ...] = ()

    def __init__(self, solved_tolerance: float = 1e-6):
        self.solved_tolerance = float(solved_tolerance)

    def figures(self, env: Any, episodes: Sequence[Any]) -> dict[str, float]:
        returns = [float(e.ret) for e in episodes]
        if not returns:
            return {}
        return {
            "normalised_return_mean": math.fsum(returns) / len(returns),
            "solved_fraction": sum(r >= 1.0 - self.solved_tolerance for r in returns) / len(returns),
        }

    def plots(self, env: Any, episodes: Sequence[Any], out_dir: Path, title: str) -> list[Path]:
        return []


_figures_registered = False


def _register_figures() -> None:
    global _figures_registered
    if not _figures_registered:
        from popgym.core.env import POPGymEnv

        from ibrl.core.evaluation import register_env_figures

        register_env_figures(POPGymEnv, POPGymFigures)
        _figures_registered = True
