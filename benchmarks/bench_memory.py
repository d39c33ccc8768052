"""Resident memory over a long run: a chain with ``capacity`` stays at the capacity and RSS stays flat.

    python benchmarks/bench_memory.py [--steps 1000000] [--capacity 100000] [--agent nsm]
                                      [--uncapped-steps 1000000] [--every 100000] [--source stream|maze]

An agent (NSM by default) learns on a long reproducible stream: the grid
robot world of ``benchmarks/stream.py`` (Khepera-shaped observations, no
physics) or, with ``--source maze``, the ``ibrl/McCallumMaze-v0`` env.
Every ``--every`` steps the script samples the process's resident set size
(``VmRSS`` in ``/proc/self/status``; ``resource.getrusage`` peak elsewhere),
the chain's length and allocated slots, and the metric's index size, then
prints one table per run: first with ``capacity`` (the chain must stay at
the capacity and RSS flat once it is reached), then (in a fresh process,
so the first run's freed memory is not its baseline) the same stream
without a capacity up to ``--uncapped-steps`` or ``--max-rss-mb``,
whichever comes first (the chain and RSS grow with the stream).

Bytes per instance are reported two ways: the numpy storage of the chain
plus the metric's index divided by the instances held, and the growth of
RSS divided by the instances added in the uncapped run.

This is a benchmark (printed tables), never a timed assertion; the test
suite has a short version (``tests/test_robustness_core.py``).
"""

from __future__ import annotations

import argparse
import gc
import os
import resource
import subprocess
import sys
import time

import gymnasium as gym
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from stream import NVEC, make_stream  # noqa: E402

import ibrl  # noqa: E402,F401  (registers the envs)
from ibrl.agents import make_agent  # noqa: E402
from ibrl.core import MemoryAccounting, mark_global_features  # noqa: E402


def rss_bytes() -> int:
    """Current resident set size (Linux ``VmRSS``); the peak from ``getrusage`` where /proc is missing."""
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return peak if sys.platform == "darwin" else peak * 1024


def _stream_source(n_steps: int, seed: int):
    """A step function over the precomputed grid-robot stream (generated before the first RSS sample)."""
    actions, feats, rewards = make_stream(n_steps, seed=seed)
    space = mark_global_features(gym.spaces.MultiDiscrete(NVEC), (0, 1))

    def drive(agent, t):
        if actions[t] < 0:
            agent.begin_episode(feats[t])
        else:
            agent.step(feats[t], float(rewards[t]), False, False, int(actions[t]))

    return space, gym.spaces.Discrete(3), drive


def _maze_source(seed: int):
    env = gym.make("ibrl/McCallumMaze-v0")
    state = {"action": None}

    def drive(agent, t):
        if state["action"] is None:
            obs, info = env.reset(seed=seed if t == 0 else None)
            state["action"] = agent.begin_episode(obs, info)
            return
        obs, reward, terminated, truncated, _ = env.step(state["action"])
        state["action"] = agent.step(obs, reward, terminated, truncated)
        if terminated or truncated:
            state["action"] = None

    return env.observation_space, env.action_space, drive


def measure(args, capacity: int | None, n_steps: int) -> tuple[list[tuple], dict]:
    if args.source == "maze":
        obs_space, act_space, drive = _maze_source(args.seed)
    else:
        obs_space, act_space, drive = _stream_source(n_steps, args.seed)
    agent = make_agent(args.agent, obs_space, act_space, seed=args.seed, capacity=capacity)
    chain, metric = agent.chain, agent.metric_state  # the metric's running state on the chain
    gc.collect()
    base = rss_bytes()
    rows = [(0, 0, chain.physical_size, 0, base, 0.0)]
    started = time.perf_counter()
    stopped = None
    for t in range(n_steps):
        drive(agent, t)
        if (t + 1) % args.every == 0 or t + 1 == n_steps:
            rss = rss_bytes()
            index = metric.index_size() if hasattr(metric, "index_size") else float("nan")
            rows.append((t + 1, len(chain), chain.physical_size, index, rss, time.perf_counter() - started))
            print(f"  {t + 1:>9,d} steps  chain {len(chain):>9,d}  RSS {rss / 2**20:8.1f} MiB", file=sys.stderr)
            if capacity is None and rss > args.max_rss_mb * 2**20:
                stopped = f"stopped at {t + 1:,d} steps: RSS above --max-rss-mb {args.max_rss_mb}"
                break
            if capacity is None and time.perf_counter() - started > args.time_budget:
                stopped = f"stopped at {t + 1:,d} steps: --time-budget {args.time_budget:g} s used up"
                break
    storage = chain.nbytes() + (metric.nbytes() if isinstance(metric, MemoryAccounting) else 0)
    summary = {
        "capacity": capacity,
        "instances": len(chain),
        "storage_bytes_per_instance": storage / max(len(chain), 1),
        "chain_bytes_per_slot": chain.nbytes() / chain.physical_size,
        "rss_growth_bytes_per_instance": (rows[-1][4] - base) / max(len(chain), 1),
        "stopped": stopped,
        "seconds": rows[-1][5],
    }
    return rows, summary


def print_table(title: str, rows: list[tuple], summary: dict) -> None:
    print(f"\n### {title}\n")
    print("| steps | chain length | slots allocated | metric index | RSS (MiB) | RSS change (MiB) | seconds |")
    print("|---:|---:|---:|---:|---:|---:|---:|")
    base = rows[0][4]
    for steps, length, slots, index, rss, secs in rows:
        idx = f"{index:,d}" if isinstance(index, (int, np.integer)) else "n/a"
        print(f"| {steps:,d} | {length:,d} | {slots:,d} | {idx} | {rss / 2**20:.1f} | "
              f"{(rss - base) / 2**20:+.1f} | {secs:.1f} |")
    print()
    print(f"- numpy storage (chain + metric index): {summary['storage_bytes_per_instance']:.1f} bytes per instance held"
          f" ({summary['chain_bytes_per_slot']:.1f} bytes per chain slot)")
    print(f"- RSS growth from the start: {summary['rss_growth_bytes_per_instance']:.1f} bytes per instance held")
    if summary["stopped"]:
        print(f"- {summary['stopped']}")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=1_000_000, help="0: skip the run with capacity")
    parser.add_argument("--capacity", type=int, default=100_000)
    parser.add_argument("--uncapped-steps", type=int, default=1_000_000, help="0: skip the run without capacity")
    parser.add_argument("--every", type=int, default=100_000, help="sample RSS every N steps")
    parser.add_argument("--agent", default="nsm", help="an agent preset: nsm, wnnm, kernel")
    parser.add_argument("--source", choices=("stream", "maze"), default="stream")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--max-rss-mb", type=float, default=4096.0, help="stop the uncapped run past this RSS")
    parser.add_argument("--time-budget", type=float, default=900.0, help="seconds for the uncapped run")
    parser.add_argument("--only", choices=("capped", "uncapped"), help=argparse.SUPPRESS)  # one run, this process
    args = parser.parse_args(argv)

    if args.only is None:  # each run in a fresh process, so one run's freed memory is not the next one's baseline
        print(f"# bench_memory: agent {args.agent}, source {args.source}, numpy {np.__version__}, python "
              f"{sys.version.split()[0]}", flush=True)
        passed = [a for a in (argv if argv is not None else sys.argv[1:])]
        for only, steps in (("capped", args.steps), ("uncapped", args.uncapped_steps)):
            if steps:
                subprocess.run([sys.executable, os.path.abspath(__file__), *passed, "--only", only], check=True)
        return 0
    if args.only == "capped":
        rows, summary = measure(args, args.capacity, args.steps)
        print_table(f"{args.agent}, capacity {args.capacity:,d}, {args.steps:,d} steps", rows, summary)
        after_fill = [r for r in rows if r[0] >= 2 * args.capacity]
        if len(after_fill) >= 2:
            drift = (after_fill[-1][4] - after_fill[0][4]) / 2**20
            print(f"- RSS drift from step {after_fill[0][0]:,d} (chain full) to {after_fill[-1][0]:,d}: "
                  f"{drift:+.1f} MiB")
        held = {r[1] for r in rows if r[0] >= args.capacity}
        print(f"- chain length once full: {sorted(held)}")
    else:
        rows, summary = measure(args, None, args.uncapped_steps)
        print_table(f"{args.agent}, no capacity, up to {args.uncapped_steps:,d} steps", rows, summary)
    sys.stdout.flush()
    return 0


if __name__ == "__main__":
    sys.exit(main())
