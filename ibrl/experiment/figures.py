"""Figures computed from evaluation episodes: generic ones and env-specific hooks.

Every env gets ``eval_return_mean``, ``eval_return_std`` and
``eval_episode_length_mean``; an agent with neighbourhoods on an env with
``info["true_state"]`` also gets ``neighbour_purity`` and
``neighbour_distinct_states``
(:func:`ibrl.agents.diagnostics.aggregate_neighbourhood`).  An env whose
evaluation ``info`` carries what a hook needs gets its figures too;
:class:`KheperaHook` computes the seed paper's (Ribeiro & Hemerly 1999)
from the ``info`` sequences and draws the Figure-2-style paths.  A new env adds a hook to :data:`EVAL_HOOKS`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from ibrl.agents.diagnostics import aggregate_neighbourhood


@dataclass
class EvalEpisode:
    """One evaluation episode as it happened (infos[0] is the reset's info)."""

    start: Any = None
    actions: list[int] = field(default_factory=list)
    rewards: list[float] = field(default_factory=list)
    layers: list[str] = field(default_factory=list)
    infos: list[dict] = field(default_factory=list)
    collisions: int = 0
    diagnostics: list[dict] = field(default_factory=list)  # per step: the player's neighbourhood_diagnostics()

    @property
    def ret(self) -> float:
        return float(sum(self.rewards))

    @property
    def length(self) -> int:
        return len(self.actions)

    @property
    def overrides(self) -> int:
        from ibrl.core.arbiter import LEARNER

        return sum(1 for layer in self.layers if layer != LEARNER)


def generic_figures(episodes: Sequence[EvalEpisode]) -> dict[str, float]:
    returns = np.array([e.ret for e in episodes], dtype=float)
    lengths = np.array([e.length for e in episodes], dtype=float)
    return {
        "eval_return_mean": float(returns.mean()) if returns.size else math.nan,
        "eval_return_std": float(returns.std()) if returns.size else math.nan,
        "eval_episode_length_mean": float(lengths.mean()) if lengths.size else math.nan,
        "eval_episodes": int(len(episodes)),
        "eval_reflex_activations": int(sum(e.overrides for e in episodes)),
        "eval_collisions": int(sum(e.collisions for e in episodes)),
        **aggregate_neighbourhood(e.diagnostics for e in episodes),
    }


#: ``steps_to_criterion``: within this fraction of the run's best evaluation return.
CRITERION_TOLERANCE = 0.05


def criterion_threshold(best: float, tolerance: float = CRITERION_TOLERANCE) -> float:
    """The return a greedy evaluation must reach: ``best - tolerance * |best|``.

    Using ``|best|`` keeps the threshold *below* the best return whatever its
    sign: best 10 gives 9.5, best -100 gives -105, best 0 gives 0.
    """
    return float(best) - float(tolerance) * abs(float(best))


def steps_to_criterion(eval_rows: Sequence[dict], tolerance: float = CRITERION_TOLERANCE,
                       key: str = "eval_return_mean", best: float | None = None) -> int | None:
    """The first evaluation step whose greedy return is within ``tolerance`` of the run's best.

    ``eval_rows`` are a run's evaluation rows (``evaluations.csv``: the
    periodic ones every ``train.eval_interval`` steps and the final one), each
    with ``step`` and ``key``.  With ``best`` the largest finite ``key`` over
    all rows, the criterion is ``key >= best - tolerance * |best|``
    (:func:`criterion_threshold`), and the result is the smallest ``step`` of
    a row meeting it.  Rows are taken in step order; rows whose value is
    missing or not finite are skipped.  ``None`` when no row has a finite
    value.  The resolution is the evaluation interval: a run good at its
    first evaluation scores ``train.eval_interval``, not less.

    ``best`` replaces the run's own best by a fixed reference (``ibrl-report
    --steps-to-target`` passes the best group's mean final return on the
    problem); then ``None`` also means "never reached".
    """
    rows = []
    for row in eval_rows:
        try:
            step, value = int(float(row["step"])), float(row[key])
        except (KeyError, TypeError, ValueError):
            continue
        if math.isfinite(value):
            rows.append((step, value))
    if not rows:
        return None
    rows.sort(key=lambda sv: sv[0])
    threshold = criterion_threshold(max(v for _, v in rows) if best is None else best, tolerance)
    return next((step for step, value in rows if value >= threshold), None)


def dance_turns(actions: Sequence[int], left: int, right: int) -> int:
    """Left-right-left and right-left-right reversals in an action sequence (the paper's "dance")."""
    a = list(actions)
    return sum(
        1
        for i in range(len(a) - 2)
        if (a[i], a[i + 1], a[i + 2]) in ((left, right, left), (right, left, right))
    )


class KheperaHook:
    """The Khepera light room's figures and path plot.

    Per start ``k``: ``final_distance_mm_<k>``, ``min_distance_mm_<k>``,
    ``mean_light_<k>`` (mean reward = light reception), ``dance_turns_<k>``;
    and over the starts: their means, ``collisions``, ``reflex_activations``,
    ``dance_turns`` (sum) and ``starts_reached`` (final distance within
    ``eval.reach_radius_mm``).
    """

    info_keys = ("position", "distance_to_light", "collision")

    def applies(self, env: Any, episodes: Sequence[EvalEpisode]) -> bool:
        return bool(episodes) and bool(episodes[0].infos) and "distance_to_light" in episodes[0].infos[0]

    def figures(self, env: Any, episodes: Sequence[EvalEpisode], reach_radius_mm: float) -> dict[str, float]:
        from ibrl.envs.khepera import TURN_LEFT, TURN_RIGHT

        out: dict[str, float] = {}
        finals, minima, lights, dances = [], [], [], []
        for k, ep in enumerate(episodes):
            dist = [float(i["distance_to_light"]) for i in ep.infos]
            finals.append(dist[-1])
            minima.append(min(dist))
            lights.append(float(np.mean(ep.rewards)) if ep.rewards else math.nan)
            dances.append(dance_turns(ep.actions, TURN_LEFT, TURN_RIGHT))
            out[f"final_distance_mm_{k}"] = finals[-1]
            out[f"min_distance_mm_{k}"] = minima[-1]
            out[f"mean_light_{k}"] = lights[-1]
            out[f"dance_turns_{k}"] = dances[-1]
        out.update(
            final_distance_mm_mean=float(np.mean(finals)),
            min_distance_mm_mean=float(np.mean(minima)),
            mean_light=float(np.mean(lights)),
            collisions=int(sum(e.collisions for e in episodes)),
            reflex_activations=int(sum(e.overrides for e in episodes)),
            dance_turns=int(sum(dances)),
            starts_reached=int(sum(d <= reach_radius_mm for d in finals)),
            reach_radius_mm=float(reach_radius_mm),
        )
        return out

    def plots(self, env: Any, episodes: Sequence[EvalEpisode], out_dir: Path, title: str) -> list[Path]:
        from ibrl.envs.khepera import plot_paths

        paths = [np.array([i["position"] for i in ep.infos], dtype=float) for ep in episodes]
        labels = [f"start {k}: {ep.start}" for k, ep in enumerate(episodes)]
        target = Path(out_dir) / "paths.png"
        plot_paths(env.unwrapped.layout, paths, target, title=title, labels=labels)
        return [target]


EVAL_HOOKS: list[Any] = [KheperaHook()]


def hook_for(env: Any, episodes: Sequence[EvalEpisode]):
    """The first hook that applies to these episodes, or ``None``."""
    for hook in EVAL_HOOKS:
        if hook.applies(env, episodes):
            return hook
    return None


def info_keys_to_keep(env: Any) -> tuple[str, ...] | None:
    """Which info keys evaluation episodes keep (``None``: all)."""
    keys: set[str] = set()
    for hook in EVAL_HOOKS:
        keys.update(getattr(hook, "info_keys", ()))
    return tuple(keys) if keys else None
