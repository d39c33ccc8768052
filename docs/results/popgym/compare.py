"""Print the comparison of ibrl's best agent with the recurrent deep baseline per POPGym task (Markdown on stdout).

    .venv/bin/python docs/results/popgym/compare.py multirun/popgym/easy100k \\
        --baseline docs/results/popgym/deep_baseline.csv --settings small --steps 10000 100000

Per task and budget (each of ``--steps``):

* the seeds: those of the baseline's rows (``--baseline``, the rows measured
  with ``--settings``) that the ibrl agent covering most of them also ran;
  every figure of the row is over exactly these seeds;
* ibrl's best agent: of the agents of the sweep (``random`` left out) that
  ran all those seeds, the one whose mean greedy normalised return at that
  budget (``evaluations.csv``, as ``tables.py`` reads it) is highest: the max
  is taken over the agents run and over the reported seeds, not chosen on
  other seeds;
* with ``--agents``, only those agents are candidates: ``--agents nsm``
  compares one agent fixed in advance, with no max over agents;
* its mean ± 95% half-width (Student t) and the baseline's, over the same
  seeds, and whether ibrl's mean is at or above the baseline's.

The last line counts, at the last of ``--steps``, the tasks where ibrl's best
agent is at or above the baseline, of the tasks with both sides at the same
seeds (issue 19's second target asks for at least half of them), and those
where ibrl's 95% interval lies wholly above the baseline's (a difference the
seeds resolve; never with one seed).
"""

from __future__ import annotations

import argparse
import csv
import sys
from collections import defaultdict
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from tables import _runs  # noqa: E402  (the sweep reader of the other tables)

from ibrl.core.sums import sequential_sum  # noqa: E402
from ibrl.experiment.report import summarise  # noqa: E402

#: half the last decimal the baseline's CSV keeps (``normalised_return_mean`` is written with 4)
CSV_PRECISION = 5e-5
#: the page's task order: the issue's two diagnostic tasks first
ORDER = ("RepeatFirstEasy", "RepeatPreviousEasy", "AutoencodeEasy", "CountRecallEasy", "MultiarmedBanditEasy",
         "HigherLowerEasy", "BattleshipEasy", "ConcentrationEasy", "MineSweeperEasy", "LabyrinthEscapeEasy",
         "LabyrinthExploreEasy")


def _cell(values: list[float]) -> str:
    s = summarise(values)
    return f"{s['mean']:.3f} ± {s['ci95']:.3f}" if len(values) > 1 else f"{s['mean']:.3f}"


def _baseline(path: Path, settings: str) -> dict[tuple[str, int], dict[int, float]]:
    """``(task, budget) -> seed -> normalised return`` of the baseline's rows measured with ``settings``."""
    out: dict[tuple[str, int], dict[int, float]] = defaultdict(dict)
    with path.open(newline="") as fh:
        for row in csv.DictReader(fh):
            if row["settings"] == settings:
                out[(row["task"], int(row["budget"]))][int(row["seed"])] = float(row["normalised_return_mean"])
    return out


def compare(sweep: Path, baseline: Path, settings: str, steps: list[int],
            agents: list[str] | None = None) -> list[str]:
    """The Markdown lines of the comparison table and its count (``agents``: only these are ibrl's candidates)."""
    runs = _runs(sweep)
    base = _baseline(baseline, settings)
    agents_of: dict[str, dict[str, dict[int, dict[int, float]]]] = defaultdict(dict)
    for (task, agent), seeds in runs.items():
        if agent != "random" and (agents is None or agent in agents):
            agents_of[task][agent] = seeds
    head = ["task", "env steps", "ibrl's best agent", "ibrl", f"RecurrentPPO ({settings})", "seeds", "ibrl ≥ baseline"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    verdicts: dict[int, list[bool]] = defaultdict(list)
    clear: dict[int, list[bool]] = defaultdict(list)  # ibrl's 95% interval wholly above the baseline's
    tasks = sorted({t for t, _ in base} | set(agents_of), key=lambda t: (ORDER.index(t) if t in ORDER else 99, t))
    for task in tasks:
        for step in steps:
            theirs = base.get((task, step), {})
            ours = {agent: {s for s, curve in seeds.items() if step in curve}
                    for agent, seeds in agents_of.get(task, {}).items()}
            covered = max((sorted(set(theirs) & ran) for ran in ours.values()), key=len, default=[])
            label = f"{step:,}"
            if not covered:
                have = "no baseline row" if not theirs else "no ibrl run at the baseline's seeds"
                lines.append(f"| {task} | {label} | – | – | "
                             f"{_cell(list(theirs.values())) if theirs else '–'} | – | {have} |")
                continue
            means = {agent: sequential_sum(agents_of[task][agent][s][step] for s in covered) / len(covered)
                     for agent, ran in ours.items() if set(covered) <= ran}
            best = max(sorted(means), key=lambda a: means[a])
            ibrl = [agents_of[task][best][s][step] for s in covered]
            deep = [theirs[s] for s in covered]
            # the CSV keeps 4 decimals: equal to that precision is equal (never-escaping Labyrinth runs, -0.999 both)
            above = sequential_sum(ibrl) / len(ibrl) >= sequential_sum(deep) / len(deep) - CSV_PRECISION
            verdicts[step].append(above)
            ours_s, theirs_s = summarise(ibrl), summarise(deep)
            # nan (one seed) compares False: a single seed is never clearly above
            clear[step].append(ours_s["mean"] - ours_s["ci95"] > theirs_s["mean"] + theirs_s["ci95"])
            lines.append(f"| {task} | {label} | {best} (of {len(means)}) | {_cell(ibrl)} | {_cell(deep)} | "
                         f"{','.join(map(str, covered))} | {'yes' if above else 'no'} |")
    last = steps[-1]
    lines.append("")
    lines.append(f"ibrl ≥ baseline on {sum(verdicts[last])} of {len(verdicts[last])} tasks at {last:,} steps"
                 f" (target: at least half; the two 95% intervals apart on {sum(clear[last])})" + "".join(
                     f"; {sum(verdicts[s])} of {len(verdicts[s])} at {s:,}" for s in steps[:-1]))
    return lines


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("sweep", type=Path, help="a folder of ibrl runs (searched recursively for metrics.json)")
    parser.add_argument("--baseline", type=Path, default=Path(__file__).with_name("deep_baseline.csv"))
    parser.add_argument("--settings", default="small", help="the baseline rows' settings column")
    parser.add_argument("--steps", type=int, nargs="+", default=[10000, 100000])
    parser.add_argument("--agents", nargs="+", metavar="NAME",
                        help="only these agents are ibrl's candidates (e.g. one agent fixed in advance: no max)")
    args = parser.parse_args(argv)
    print("\n".join(compare(args.sweep, args.baseline, args.settings, args.steps, args.agents)))


if __name__ == "__main__":
    main()
