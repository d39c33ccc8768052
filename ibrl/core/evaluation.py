"""The record of an evaluated episode, the generic figures over such records, and env figures hooks.

Numpy only, so that envs (which know their own figures: distances to a
lamp, collisions, paths) can implement :class:`EnvFigures` and register it
here with :func:`register_env_figures`, and the experiment layer, which
computes and writes the figures, finds the hook with :func:`env_figures_for`
without naming any env.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping, Protocol, Sequence, runtime_checkable

import numpy as np

from ibrl.core.arbiter import LEARNER
from ibrl.core.sums import sequential_sum


@dataclass
class EvalEpisode:
    """One evaluation episode as it happened.

    ``infos[0]`` is the reset's ``info``, ``infos[k]`` the one after action
    ``actions[k-1]`` (so ``len(infos) == length + 1``); ``layers[k]`` names
    the arbiter layer that chose ``actions[k]`` (:data:`~ibrl.core.LEARNER`
    for the learner).  Only the info keys the env's figures hook asks for
    are kept (all of them when the env has no hook).
    """

    start: Any = None
    actions: list[int] = field(default_factory=list)
    rewards: list[float] = field(default_factory=list)
    layers: list[str] = field(default_factory=list)
    infos: list[dict] = field(default_factory=list)
    counts: dict[str, int] = field(default_factory=dict)  # the env's declared info counters (name -> steps)
    diagnostics: list[dict] = field(default_factory=list)  # per step: the player's neighbourhood_diagnostics()

    @property
    def ret(self) -> float:
        """The undiscounted return (sum of the env's rewards)."""
        return float(sequential_sum(self.rewards))

    @property
    def length(self) -> int:
        return len(self.actions)

    @property
    def overrides(self) -> int:
        """Steps on which a layer above the learner chose the action."""
        return sum(1 for layer in self.layers if layer != LEARNER)


def generic_figures(episodes: Sequence[EvalEpisode], counters: Sequence[str] = (),
                    count_overrides: bool = False) -> dict[str, float]:
    """Figures every env gets: mean/std return, mean length, episode count; and what the parts declare.

    ``eval_reflex_activations`` (steps a layer above the learner chose) only
    with ``count_overrides`` (an arbiter with layers); ``eval_<name>`` for
    each of the env's declared ``counters`` (summed over the episodes).
    Means and standard deviations are NaN when ``episodes`` is empty.
    """
    returns = np.array([e.ret for e in episodes], dtype=float)
    lengths = np.array([e.length for e in episodes], dtype=float)
    figures: dict[str, float] = {
        "eval_return_mean": float(returns.mean()) if returns.size else math.nan,
        "eval_return_std": float(returns.std()) if returns.size else math.nan,
        "eval_episode_length_mean": float(lengths.mean()) if lengths.size else math.nan,
        "eval_episodes": int(len(episodes)),
    }
    if count_overrides:
        figures["eval_reflex_activations"] = int(sum(e.overrides for e in episodes))
    for name in counters:
        figures[f"eval_{name}"] = int(sum(e.counts.get(name, 0) for e in episodes))
    figures.update(aggregate_neighbourhood(e.diagnostics for e in episodes))
    return figures


def aggregate_neighbourhood(per_episode: Iterable[Sequence[Mapping[str, Any]]]) -> dict[str, float]:
    """Evaluation summary of per-step diagnostics (one sequence per episode).

    Over the steps whose purity is defined (at least one neighbour with a
    known true state, current state known): ``neighbour_purity`` the mean
    purity, ``neighbour_distinct_states`` the mean number of distinct true
    states.  Returns ``{}`` when no step qualifies (an agent without
    neighbourhoods, an env without ``info["true_state"]``), so runs that
    cannot be diagnosed add no columns to ``metrics.json``.
    """
    purities, distinct = [], []
    for episode in per_episode:
        for step in episode:
            p = float(step.get("purity", math.nan))
            if math.isfinite(p):
                purities.append(p)
                distinct.append(float(step["distinct_states"]))
    if not purities:
        return {}
    return {
        "neighbour_purity": sequential_sum(purities) / len(purities),
        "neighbour_distinct_states": sequential_sum(distinct) / len(distinct),
    }


def dance_turn_steps(actions: Sequence[int], left: int, right: int) -> list[int]:
    """The steps ``k`` at which ``actions[k:k+3]`` is left-right-left or right-left-right (the seed paper's "dance")."""
    a = list(actions)
    reversals = ((left, right, left), (right, left, right))
    return [k for k in range(len(a) - 2) if (a[k], a[k + 1], a[k + 2]) in reversals]


def dance_turns(actions: Sequence[int], left: int, right: int) -> int:
    """How many left-right-left and right-left-right reversals an action sequence holds (:func:`dance_turn_steps`)."""
    return len(dance_turn_steps(actions, left, right))


@runtime_checkable
class EnvFigures(Protocol):
    """An env's own evaluation figures and plots (the hook an env registers).

    ``info_keys`` lists the ``info`` entries evaluation episodes must keep
    for it (``None``: all).  ``figures`` returns extra figures (str ->
    number) merged into the generic ones; ``plots`` draws into ``out_dir``
    and returns the files written.  Both receive the evaluation env and the
    evaluated episodes.
    """

    info_keys: tuple[str, ...] | None

    def figures(self, env: Any, episodes: Sequence[EvalEpisode]) -> dict[str, float]:
        ...

    def plots(self, env: Any, episodes: Sequence[EvalEpisode], out_dir: Path, title: str) -> list[Path]:
        ...


_ENV_FIGURES: dict[type, Callable[..., EnvFigures]] = {}


def register_env_figures(env_type: type, factory: Callable[..., EnvFigures]) -> None:
    """Register ``factory(**options) -> EnvFigures`` for envs whose unwrapped env is an ``env_type``.

    Envs call this when their package is imported (which making them does).
    Registering the same type again replaces the factory.
    """
    if not isinstance(env_type, type) or not callable(factory):
        raise TypeError(f"register_env_figures needs a class and a callable, got {env_type!r}, {factory!r}")
    _ENV_FIGURES[env_type] = factory


def env_figures_for(env: Any, **options: Any) -> EnvFigures | None:
    """The figures hook registered for ``env`` (looked up along its unwrapped class's MRO), or ``None``.

    ``options`` go to the hook's factory (``eval.figures`` in the config).
    """
    unwrapped = getattr(env, "unwrapped", env)
    for cls in type(unwrapped).__mro__:
        factory = _ENV_FIGURES.get(cls)
        if factory is not None:
            return factory(**options)
    return None
