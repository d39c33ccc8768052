"""A long training run from the command line, this checkout against others, in alternation.

    python benchmarks/bench_train.py [--against /path/to/other/checkout ...] [--steps 100000] [--rounds 3]
                                     [--defaults] [--cold | --no-fill] [-- hydra overrides ...]

Runs ``python -m ibrl agent=nsm train.steps=STEPS train.eval_interval=0
train.checkpoint_interval=0 output.plots=false`` (plus any overrides after
``--``) once per checkout per round, in turn (this checkout, then each
``--against`` one, then again), each checkout put first on ``PYTHONPATH``.
``--defaults`` runs the issue's command instead, ``ibrl agent=nsm
train.steps=STEPS`` with each checkout's own evaluation and checkpoint
settings (plots off: they come after training).
Columns: the last "steps/s" figure the run logs (its own definition,
which differs between versions: compare it within one checkout only), the
training steps/s of its ``metrics.json`` (steps over wall time less
evaluation time; "-" for a checkout that does not record it), the
wall seconds of the whole command, the CPU seconds it used (its processes
and their children: a compile in a child process counts), and the ratios
of training steps/s, wall and CPU to the first checkout's (median over
rounds of the per-round ratio).  ``--cold`` gives every run a fresh, empty numba cache (the first
run after an install); by default the checkouts' own caches are used, filled
by a warm-up run of each first (``--no-fill``: they are filled already).

Target (issue 20): nsm 100k steps at >= 2,700 training steps/s on the
machine where the fast extra gave that.  Compare runs only on the same
machine, and prefer a quiet one: the ratios are what a loaded machine keeps.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import resource
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
RATE = re.compile(r"\(([\d.]+) (?:training )?steps/s")


def run(checkout: str, steps: int, overrides: list[str], cold: bool,
        defaults: bool = False) -> tuple[float, float, float, float]:
    """``(logged steps/s, training steps/s, wall s, CPU s)`` of one run of ``checkout``."""
    with tempfile.TemporaryDirectory(prefix="ibrl-bench-train-") as out:
        env = dict(os.environ, PYTHONPATH=os.pathsep.join([checkout, os.environ.get("PYTHONPATH", "")]))
        if cold:
            env["NUMBA_CACHE_DIR"] = os.path.join(out, "numba-cache")
        quiet = [] if defaults else ["train.eval_interval=0", "train.checkpoint_interval=0"]
        cmd = [sys.executable, "-m", "ibrl", "agent=nsm", f"train.steps={steps}", *quiet,
               "output.plots=false", "train.progress=false", f"hydra.run.dir={out}", *overrides]
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        began = time.perf_counter()
        done = subprocess.run(cmd, capture_output=True, text=True, cwd=out, env=env)
        wall = time.perf_counter() - began
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        try:
            with open(os.path.join(out, "metrics.json"), encoding="utf-8") as fh:
                training = json.load(fh).get("train_steps_per_second")
        except (OSError, ValueError):
            training = None
    if done.returncode:
        raise SystemExit(f"{checkout}: the run failed:\n{done.stderr[-2000:]}")
    rates = RATE.findall(done.stdout + done.stderr)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    logged = float(rates[-1]) if rates else float("nan")
    return logged, float("nan") if training is None else float(training), wall, cpu


def _median(values):
    return sorted(values)[len(values) // 2]


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    overrides = argv[argv.index("--") + 1:] if "--" in argv else []
    argv = argv[: argv.index("--")] if "--" in argv else argv
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--against", nargs="*", default=[], help="other checkouts (their root directories)")
    parser.add_argument("--steps", type=int, default=100_000)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--defaults", action="store_true",
                        help="each checkout's own evaluation and checkpoint settings (the issue's bare command)")
    parser.add_argument("--cold", action="store_true", help="a fresh numba cache for every run")
    parser.add_argument("--no-fill", action="store_true", help="no warm-up run (the caches are filled already)")
    args = parser.parse_args(argv)
    checkouts = [HERE] + [os.path.abspath(c) for c in args.against]
    if not args.cold and not args.no_fill:
        for checkout in checkouts:  # fill each checkout's own numba cache
            run(checkout, args.steps, overrides, False, args.defaults)
    results = {c: [] for c in checkouts}
    for _ in range(args.rounds):
        for checkout in checkouts:
            results[checkout].append(run(checkout, args.steps, overrides, args.cold, args.defaults))
    print(f"load average {os.getloadavg()}; nsm {args.steps} steps, {'cold' if args.cold else 'warm'} numba cache, "
          f"{args.rounds} rounds in alternation; {'own defaults' if args.defaults else 'no evaluation, no checkpoints'}; "
          f"overrides {overrides}")
    print(f"{'checkout':40s} {'its steps/s':>11s} {'train st/s':>10s} {'wall s':>8s} {'CPU s':>8s} "
          f"{'train/first':>11s} {'wall/first':>10s} {'CPU/first':>10s}")
    first = results[checkouts[0]]
    for checkout in checkouts:
        rows = results[checkout]
        ratios = [_median([r[i] / f[i] for r, f in zip(rows, first)]) for i in (1, 2, 3)]
        training = _median([r[1] for r in rows])
        print(f"{checkout[-40:]:40s} {_median([r[0] for r in rows]):>11.0f} "
              f"{'-' if math.isnan(training) else f'{training:.0f}':>10s} {_median([r[2] for r in rows]):>8.1f} "
              f"{_median([r[3] for r in rows]):>8.1f} "
              f"{'-' if math.isnan(ratios[0]) else f'{ratios[0]:.3f}':>11s} {ratios[1]:>10.3f} {ratios[2]:>10.3f}")


if __name__ == "__main__":
    main()
