"""Print the README's tables from a sweep of docs/results/continuous/run.sh.

    .venv/bin/python docs/results/continuous/tables.py multirun/continuous/cartpole --steps 5000 20000
    .venv/bin/python docs/results/continuous/tables.py multirun/continuous/khepera \
        --metrics final_distance_mm_mean starts_reached

One row per variant (a subfolder of the sweep, one run folder per seed):
``--steps`` gives the greedy return of ``evaluations.csv`` at those training
steps, ``--metrics`` figures of ``metrics.json``; each as the mean over the
seeds ± the 95% half-width (ibrl-report's Student t), then the last column's
value per seed, seeds in increasing order.
"""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path

from ibrl.experiment.report import summarise


def _runs(variant: Path) -> dict[int, Path]:
    runs = {}
    for run in variant.iterdir():
        if (run / "metrics.json").exists():
            runs[int(json.loads((run / "metrics.json").read_text())["seed"])] = run
    return dict(sorted(runs.items()))


def _at_step(run: Path, step: int) -> float:
    with open(run / "evaluations.csv", newline="") as f:
        for row in csv.DictReader(f):
            if int(row["step"]) == step:
                return float(row["eval_return_mean"])
    raise ValueError(f"{run}: no evaluation at step {step}")


def _cell(values: list[float]) -> str:
    s = summarise(values)
    digits = 2 if abs(s["mean"]) < 10 else 1
    return f"{s['mean']:.{digits}f} ± {s['ci95']:.{digits}f}"


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("sweep", type=Path)
    parser.add_argument("--steps", type=int, nargs="*", default=[])
    parser.add_argument("--metrics", nargs="*", default=[])
    parser.add_argument("--decimals", type=int, default=0, help="of the per-seed values")
    args = parser.parse_args(argv)
    columns = [f"return @{s}" for s in args.steps] + args.metrics
    print("| variant | seeds | " + " | ".join(columns) + " | per seed (last column) |")
    print("|---" * (len(columns) + 3) + "|")
    for variant in sorted(p for p in args.sweep.iterdir() if p.is_dir()):
        runs = _runs(variant)
        if not runs:
            continue
        table = [[_at_step(r, s) for r in runs.values()] for s in args.steps]
        table += [[float(json.loads((r / "metrics.json").read_text())[m]) for r in runs.values()]
                  for m in args.metrics]
        seeds = f"{min(runs)}–{max(runs)}" if len(runs) > 1 else str(min(runs))
        per_seed = ", ".join(f"{v:.{args.decimals}f}" for v in table[-1])
        print(f"| `{variant.name}` | {seeds} | " + " | ".join(_cell(v) for v in table) + f" | {per_seed} |")


if __name__ == "__main__":
    main()
