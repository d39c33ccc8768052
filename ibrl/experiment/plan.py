"""``ibrl-plan``: the gamma-optimal policy of a Khepera room, through the run's own env and arbiter.

An oracle reference, not a learner: it knows the robot's pose.  The command
composes the same config as ``ibrl`` (same groups, same overrides), builds
the env and the arbiter exactly as a run would, explores every pose a
noise-free robot reaches from the evaluation starts
(:func:`ibrl.envs.khepera.planning.build_pose_graph`), solves the optimal
action values by value iteration with the update rule's ``gamma`` and the
arbiter's reflex penalty, and prints the greedy optimal path of every start:
its final and minimum distance to the lamp, the first step within the reach
radius, and how many of its steps were dark (reward 0).  It writes
``plan.json`` and ``plan.png`` (the paths over the room's reward map) into
``--out``.

Examples::

    ibrl-plan                          # the paper room with the paper's arbiter, gamma 0.9
    ibrl-plan env.room=shadow --out plans/shadow
    ibrl-plan arbiter.reflex_penalty=-1 --gamma 0.95
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

from ibrl.core.errors import ConfigError
from ibrl.core.sums import sequential_sum
from ibrl.experiment.errors import OneLineArgumentParser, run_reporting_user_errors


def compose_config(overrides: list[str]):
    """The config ``ibrl <overrides>`` would run (Hydra's compose API, the packaged configs)."""
    from hydra import compose, initialize_config_module

    from ibrl.experiment.app import register

    from hydra.errors import HydraException
    from omegaconf.errors import OmegaConfBaseException

    register()
    with initialize_config_module("ibrl.conf", version_base="1.3"):
        try:
            return compose("config", overrides=list(overrides))
        except (HydraException, OmegaConfBaseException) as exc:  # a typo, an unknown option, a wrong type
            raise ConfigError(f"{exc}{f' ({exc.__cause__})' if exc.__cause__ else ''}") from exc


def plan_figures(paths, radius: float) -> dict:
    """Per start ``k`` and overall: what the issue's criteria read off the optimal paths."""
    out: dict = {"reach_radius_mm": radius}
    for k, path in enumerate(paths):
        out[f"final_distance_mm_{k}"] = path.final_distance
        out[f"min_distance_mm_{k}"] = path.min_distance
        out[f"steps_to_reach_{k}"] = path.steps_to_within(radius)
        out[f"dark_steps_{k}"] = path.dark_steps
        out[f"reflex_activations_{k}"] = sum(path.overridden)
    out["final_distance_mm_mean"] = sequential_sum(p.final_distance for p in paths) / len(paths)
    out["starts_reached"] = sum(1 for p in paths if p.final_distance <= radius)
    return out


def main(argv: list[str] | None = None) -> int:
    parser = OneLineArgumentParser(
        prog="ibrl-plan", description=__doc__.split("\n\n")[0],
        epilog="Any other argument is a Hydra override, as for `ibrl` (e.g. env.room=shadow).")
    parser.add_argument("--out", default="plan", help="folder for plan.json and plan.png (default: ./plan)")
    parser.add_argument("--gamma", type=float, default=None, help="discount (default: the update rule's gamma, or 0.9)")
    parser.add_argument("--steps", type=int, default=None, help="path length (default: eval.max_steps, or 100)")
    parser.add_argument("--no-plot", action="store_true", help="do not draw plan.png")
    args, overrides = parser.parse_known_args(argv)
    overrides = parser.refuse_unknown_options(overrides)  # --gama 0.5 is a typo, not a Hydra override
    return run_reporting_user_errors("ibrl-plan", lambda: _plan(args, overrides))


def _plan(args, overrides: list[str]) -> int:
    from omegaconf import OmegaConf

    from ibrl.envs.khepera.figures import REACH_RADIUS_MM
    from ibrl.envs.khepera.planning import plan
    from ibrl.experiment.build import build_arbiter, build_env
    from ibrl.experiment.logs import write_json

    cfg = compose_config(overrides)
    env = build_env(cfg.env)
    if not hasattr(env.unwrapped, "layout"):
        raise ConfigError(f"ibrl-plan plans in a Khepera room; env {cfg.env.get('id')!r} has no layout")
    arbiter = build_arbiter(cfg.arbiter)
    penalty = arbiter.reflex_penalty
    def setting(key, fallback):  # the config's value, or the fallback when the key is missing or null
        value = OmegaConf.select(cfg, key, default=None)
        return fallback if value is None else value

    gamma = args.gamma if args.gamma is not None else float(setting("update.gamma", 0.9))
    steps = args.steps if args.steps is not None else int(setting("eval.max_steps", 100))
    radius = float(setting("eval.figures.reach_radius_mm", REACH_RADIUS_MM))
    graph, _, paths = plan(env, arbiter, gamma, steps)
    room = OmegaConf.select(cfg, "env.room", default="?")
    figures = {"room": room, "gamma": gamma, "reflex_penalty": penalty, "steps": steps, "poses": len(graph.poses),
               **plan_figures(paths, radius)}
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    write_json(out / "plan.json", {**figures, "paths": [
        {"actions": p.actions, "poses": [list(q) for q in p.poses], "distances": p.distances} for p in paths]})
    print(f"room {room}: {len(graph.poses)} reachable poses, gamma {gamma}, reflex penalty {penalty}, {steps} steps")
    print(f"{'start':>5} {'from mm':>8} {'final mm':>9} {'min mm':>7} {'reach step':>10} {'dark':>5} {'reflex':>6}")
    for k, p in enumerate(paths):
        reach = p.steps_to_within(radius)
        print(f"{k:>5} {p.distances[0]:>8.0f} {p.final_distance:>9.0f} {p.min_distance:>7.0f} "
              f"{'never' if reach is None else reach:>10} {p.dark_steps:>5} {sum(p.overridden):>6}")
    print(f"starts reached (<= {radius:g} mm at the end): {figures['starts_reached']} of {len(paths)}")
    if not args.no_plot:
        from ibrl.envs.khepera.plot import plot_paths, reward_map

        layout = env.unwrapped.layout
        background = reward_map(layout, env.unwrapped.light_falloff, cell=20.0)
        png = plot_paths(layout, [[q[:2] for q in p.poses] for p in paths], out / "plan.png",
                         title=f"gamma-optimal paths, room {room} (oracle)",
                         labels=[f"start {k}: {p.final_distance:.0f} mm" for k, p in enumerate(paths)],
                         background=background)
        print(f"wrote {png}")
    print(f"wrote {out / 'plan.json'}")
    return 0 if all(math.isfinite(p.final_distance) for p in paths) else 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
