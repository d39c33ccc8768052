"""Choose ``deep_baseline.py --settings trained`` on seeds 100-102 only: the candidates, their rows, the pick.

    taskset -c 0 nice -n 5 .venv/bin/python docs/results/popgym/select_deep.py          # train (resumes)
        [--candidates select-a select-b] [--seeds 100 101 102]
    .venv/bin/python docs/results/popgym/select_deep.py --table-only                     # the table, the pick

Each candidate is a RecurrentPPO profile with the LSTM run over whole
training sequences (``whole_sequence_lstm``); each runs on the selection
tasks x seeds 100-102 to 10^5 env steps (evaluated at 10^4 on the way, 10
greedy episodes, the evaluation of ``deep_baseline.py``), appending to
``deep_baseline_selection.csv`` with the candidate's name in ``settings``.
The candidate with the highest mean normalised return at 10^5, over the
(task, seed) rows that every candidate ran, becomes ``PROFILES["trained"]``: the seeds reported (0-9)
choose nothing.
"""

from __future__ import annotations

import argparse
import importlib.util
import sys
from pathlib import Path

from ibrl.core.sums import sequential_sum

HERE = Path(__file__).resolve().parent
_spec = importlib.util.spec_from_file_location("deep_baseline", HERE.parents[2] / "benchmarks" / "deep_baseline.py")
deep = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(deep)

CSV = HERE / "deep_baseline_selection.csv"
TASKS = ("RepeatFirstEasy", "RepeatPreviousEasy", "HigherLowerEasy")
SEEDS = (100, 101, 102)
BUDGETS = (10_000, 100_000)
#: the candidates: sb3-contrib's defaults except these (all run the LSTM over whole sequences)
CANDIDATES = {
    # 8 envs x 64 steps per rollout, 4 epochs of 2 minibatches of 256: 1,568 gradient steps in 10^5
    "select-a": {"n_envs": 8, "n_steps": 64, "batch_size": 256, "n_epochs": 4, "learning_rate": 1e-3,
                 "lstm_hidden_size": 128},
    # 16 envs x 64 steps per rollout, 4 epochs of 2 minibatches of 512: 784 gradient steps in 10^5, each on
    # twice the data, at a lower learning rate
    "select-b": {"n_envs": 16, "n_steps": 64, "batch_size": 512, "n_epochs": 4, "learning_rate": 5e-4,
                 "lstm_hidden_size": 128},
}


def pick(rows: list[dict[str, str]], names: list[str]) -> dict[str, tuple[float, int]]:
    """Per candidate, the mean normalised return at the last budget over the (task, seed) rows that every
    candidate of ``names`` ran (so that no candidate is judged on other episodes), and their number."""
    at = {name: {(r["task"], r["seed"]): float(r["normalised_return_mean"]) for r in rows
                 if r["settings"] == name and int(r["budget"]) == BUDGETS[-1]} for name in names}
    common = set.intersection(*(set(v) for v in at.values())) if at else set()
    return {name: (sequential_sum(at[name][k] for k in common) / len(common), len(common)) for name in names if common}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--candidates", nargs="+", choices=sorted(CANDIDATES), default=list(CANDIDATES))
    parser.add_argument("--seeds", nargs="+", type=int, default=list(SEEDS))
    parser.add_argument("--table-only", action="store_true")
    args = parser.parse_args(argv)
    if min(args.seeds) < 100:
        parser.error("--seeds: settings are chosen on seeds >= 100 only (0-9 are the reported seeds)")
    for name, changes in CANDIDATES.items():
        deep.PROFILES[name] = {**deep.HYPERPARAMETERS, **changes, "whole_sequence_lstm": True}
    if not args.table_only:
        for name in args.candidates:
            for seed in args.seeds:
                for task in TASKS:
                    skip = deep.done_keys(deep.read_rows(CSV), 10, name)
                    deep.train_and_evaluate(task, seed, BUDGETS, 10, CSV, skip, name)
    rows = deep.read_rows(CSV)
    print(deep.table([r for r in rows if r["settings"] in CANDIDATES], markdown=True))
    means = pick(rows, list(CANDIDATES))
    for name, (mean, n) in means.items():
        print(f"{name}: mean at {BUDGETS[-1]:,} steps over the {n} (task, seed) rows all candidates ran: {mean:.3f}")
    if means:
        print("pick:", max(means, key=lambda name: means[name][0]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
