"""Print the README's tables from a sweep of docs/results/popgym/run.sh (Markdown on stdout).

    .venv/bin/python docs/results/popgym/tables.py multirun/popgym/targets --steps 10000 100000

One row per (task, agent) of the sweep (``env.task`` and ``agent`` from each
run's ``.hydra/overrides.yaml``, the agent's other overrides added to its
label):

* the normalised return of the greedy evaluation (``normalised_return_mean``
  of ``evaluations.csv``) at each of ``--steps``: mean over the seeds ± the
  95% half-width (ibrl-report's Student t);
* ``>= 0.9``: the seeds whose evaluation at the last of ``--steps`` is at
  least 0.9, of the seeds run;
* steps to 0.9: the mean over the seeds of the first evaluation step at
  which the return has come 90% of the way from the random agent's mean
  (same task, same sweep) to that seed's own final value, ``-`` for a seed
  whose final value is not at least :data:`LEARNT` above the random mean
  (nothing learnt: a 10-episode evaluation's noise is ~0.1), the count of
  such seeds in brackets;
* the last column's value per seed, seeds in increasing order.

``--plots DIR`` also draws ``learning_curves_<task>.png`` there: per agent,
the mean normalised return of the greedy evaluations against training steps
with its 95% band (ibrl-report draws one figure per env id, and every task
here is ``ibrl/POPGym-v0``).
"""

from __future__ import annotations

import argparse
import csv
import json
from collections import defaultdict
from pathlib import Path

import yaml

from ibrl.core.sums import sequential_sum
from ibrl.experiment.report import summarise

KEY = "normalised_return_mean"
#: how far above the random agent's mean a seed's final return must be to count as having learnt something
LEARNT = 0.2


def _curve(run: Path) -> dict[int, float]:
    with open(run / "evaluations.csv", newline="") as f:
        return {int(row["step"]): float(row[KEY]) for row in csv.DictReader(f)}


def _runs(sweep: Path) -> dict[tuple[str, str], dict[int, dict[int, float]]]:
    """``(task, agent label) -> seed -> evaluation curve``."""
    groups: dict[tuple[str, str], dict[int, dict[int, float]]] = defaultdict(dict)
    for metrics in sorted(sweep.rglob("metrics.json")):
        run = metrics.parent
        overrides = yaml.safe_load((run / ".hydra" / "overrides.yaml").read_text())
        values = dict(o.split("=", 1) for o in overrides if "=" in o)
        task = values.pop("env.task", "?")
        seed = int(json.loads(metrics.read_text())["seed"])
        agent = values.pop("agent", "?")
        extra = [f"{k}={v}" for k, v in sorted(values.items())
                 if k not in ("seed", "experiment", "hydra.launcher.n_jobs") and not k.startswith(("train.", "output."))
                 and k != "hydra/launcher"]
        groups[(task, " ".join([agent, *extra]))][seed] = _curve(run)
    return groups


def _cell(values: list[float]) -> str:
    if not values:
        return "–"
    s = summarise(values)
    return f"{s['mean']:.3f} ± {s['ci95']:.3f}" if len(values) > 1 else f"{s['mean']:.3f}"


def _steps_to_90(curve: dict[int, float], chance: float) -> int | None:
    steps = sorted(curve)
    final = curve[steps[-1]]
    if final < chance + LEARNT:
        return None
    threshold = chance + 0.9 * (final - chance)
    return next(s for s in steps if curve[s] >= threshold)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("sweep", type=Path)
    parser.add_argument("--steps", type=int, nargs="+", default=[10000, 100000])
    parser.add_argument("--plots", type=Path, default=None)
    args = parser.parse_args(argv)
    groups = _runs(args.sweep)
    if args.plots is not None:
        _plot(groups, args.plots)
    chance = {task: sequential_sum(c[max(c)] for c in seeds.values()) / len(seeds)
              for (task, agent), seeds in groups.items() if agent == "random"}
    last = args.steps[-1]
    head = ["task", "agent", *(f"{s:,} steps" for s in args.steps), ">= 0.9 at " + f"{last:,}", "steps to 0.9",
            f"per seed at {last:,}"]
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    for (task, agent), seeds in sorted(groups.items()):
        at = [[c[s] for c in seeds.values() if s in c] for s in args.steps]
        final = [c.get(last) for _, c in sorted(seeds.items())]
        solved = sum(v is not None and v >= 0.9 for v in final)
        if task in chance and agent != "random":
            reached = [_steps_to_90(c, chance[task]) for c in seeds.values()]
            hits = [r for r in reached if r is not None]
            misses = len(reached) - len(hits)
            to90 = (f"{sum(hits) / len(hits):,.0f}" if hits else "–") + (f" ({misses} –)" if misses else "")
        else:
            to90 = "–"
        per_seed = " ".join("–" if v is None else f"{v:.2f}" for v in final)
        print(f"| {task} | {agent} | " + " | ".join(_cell(v) for v in at)
              + f" | {solved}/{len(seeds)} | {to90} | {per_seed} |")


def _plot(groups, out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    for task in sorted({t for t, _ in groups}):
        fig, ax = plt.subplots(figsize=(7, 4))
        for (t, agent), seeds in sorted(groups.items()):
            if t != task:
                continue
            steps = sorted(set.intersection(*(set(c) for c in seeds.values())))
            stats = [summarise([c[s] for c in seeds.values()]) for s in steps]
            mean = [st["mean"] for st in stats]
            half = [st["ci95"] if st["ci95"] == st["ci95"] else 0.0 for st in stats]
            line, = ax.plot(steps, mean, marker=".", label=f"{agent} ({len(seeds)} seeds)")
            ax.fill_between(steps, [m - h for m, h in zip(mean, half)], [m + h for m, h in zip(mean, half)],
                            color=line.get_color(), alpha=0.15)
        ax.set(title=f"{task}: greedy evaluation, mean ± 95% CI", xlabel="training steps",
               ylabel="normalised return", ylim=(-1.05, 1.05))
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="center right")
        fig.tight_layout()
        fig.savefig(out / f"learning_curves_{task}.png", dpi=100)
        plt.close(fig)


if __name__ == "__main__":
    main()
