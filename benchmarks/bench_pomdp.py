"""Benchmark the .POMDP parser and POMDPEnv stepping.

    python benchmarks/bench_pomdp.py [--steps 200000] [--repeat 5] [--states 1000]

Prints three tables: parse time (best of ``--repeat``) of the reference
files (when ``../shared/pomdp-reference`` exists) and of each shipped
problem; a generated large problem (``random_sparse_model``: ``--states``
states, 5 actions, 30 observations, 10-50 nonzeros per transition row, 10
per observation row, every kind of ``R:`` rule) written as text and parsed
back: parse time, the model's memory (``POMDPModel.nbytes``) and the peak
traced by ``tracemalloc`` while parsing and building the env, against the
targets (parse <= 2 s, model <= 50 MB); env steps per second for the
shipped problems and the large one beside ``CartPole-v1``, all in this
process, each through ``gymnasium.make`` (with its default wrappers) and
unwrapped (target: the large problem >= 1x CartPole).  Random actions are
drawn beforehand so only ``step`` (and ``reset`` at episode ends) is timed.
Last, run checkpoints on the large problem read from its file: each preset
agent trained ``--ckpt-steps`` steps (seed 0), its checkpoint's bytes beside
the chain's own file (``save_chain``) and what a pickle of the env (the old
checkpoint's env part) would add (target: checkpoint <= chain + 1 MiB).
"""

from __future__ import annotations

import argparse
import pickle
import tempfile
import time
import tracemalloc
from pathlib import Path

import gymnasium as gym
import numpy as np

import ibrl  # noqa: F401  (registers the ibrl ids)
from ibrl.envs.pomdp import PROBLEMS, POMDPEnv, parse_pomdp, write_pomdp
from ibrl.envs.pomdp.generate import random_sparse_model

REFERENCE = Path(__file__).resolve().parents[2] / "shared" / "pomdp-reference"


def best_time(fn, repeat: int) -> float:
    best = float("inf")
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best


def parse_table(repeat: int) -> list[tuple[str, int, int, int, int, float]]:
    texts: list[tuple[str, str]] = []
    if REFERENCE.is_dir():
        for f in sorted(REFERENCE.iterdir()):
            if f.suffix.lower() == ".pomdp":
                texts.append((f"{f.name} (reference)", f.read_text(encoding="utf-8")))
    for name, spec in PROBLEMS.items():
        texts.append((spec.file, spec.text()))
    rows = []
    for label, text in texts:
        m = parse_pomdp(text, source=label)
        t = best_time(lambda: parse_pomdp(text, source=label), repeat)
        rows.append((label, text.count("\n") + 1, m.n_states, m.n_actions, m.n_observations, t))
    return rows


def steps_per_second(env: gym.Env, n: int, seed: int = 0) -> float:
    actions = np.random.default_rng(seed).integers(0, env.action_space.n, n).tolist()
    env.reset(seed=seed)
    step, reset = env.step, env.reset
    t = time.perf_counter()
    for a in actions:
        _, _, term, trunc, _ = step(a)
        if term or trunc:
            reset()
    return n / (time.perf_counter() - t)


def big_problem(n_states: int, repeat: int):
    """Parse time, memory and the parsed model of the generated large problem."""
    text = write_pomdp(random_sparse_model(n_states, 5, 30, seed=0))
    model = parse_pomdp(text, source="big.POMDP")
    t = best_time(lambda: parse_pomdp(text, source="big.POMDP"), repeat)
    tracemalloc.start()
    m = parse_pomdp(text, source="big.POMDP")
    _, parse_peak = tracemalloc.get_traced_memory()
    tracemalloc.reset_peak()
    before = tracemalloc.get_traced_memory()[0]
    env = POMDPEnv(model=m)
    env_bytes = tracemalloc.get_traced_memory()[0] - before
    tracemalloc.stop()
    del env
    info = {
        "text MB": len(text) / 1e6,
        "T nonzeros": model.T_rows.nnz,
        "O nonzeros": model.O_rows.nnz,
        "R rules": len(model.R_rules),
        "parse s": t,
        "model MB (nbytes)": model.nbytes / 2**20,
        "parse peak MB (tracemalloc)": parse_peak / 2**20,
        "env tables MB (tracemalloc)": env_bytes / 2**20,
        "dense (A,S,S,Obs) rewards MB": 8 * 5 * n_states * n_states * 30 / 2**20,
    }
    return model, info


def checkpoint_table(model, steps: int) -> list[tuple[str, int, int, int, int]]:
    """Per preset: (agent, held instances, chain file bytes, checkpoint bytes, pickled env bytes)."""
    from ibrl.agents import make_agent
    from ibrl.agents.presets import PRESETS
    from ibrl.core.persistence import save_chain
    from ibrl.experiment import checkpoint as ckpt
    from ibrl.experiment.training import TrainingLoop

    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        problem = Path(tmp) / "big.POMDP"
        problem.write_text(write_pomdp(model))
        env = gym.make("ibrl/POMDP-v0", path=str(problem))
        env_pickle = len(pickle.dumps(env, protocol=pickle.HIGHEST_PROTOCOL))
        for name in PRESETS:
            agent = make_agent(name, env.observation_space, env.action_space, seed=0)
            loop = TrainingLoop(agent, env, steps, seed=0, handle_signals=False)
            loop.run()
            save_chain(agent.chain, Path(tmp) / "chain")
            ckpt.save_checkpoint(Path(tmp) / "ckpt", config={"env": {"path": str(problem)}}, agent=agent, env=env,
                                 arbiter=loop.arbiter, state=loop.state)
            rows.append((name, len(agent.chain), (Path(tmp) / "chain").stat().st_size,
                         (Path(tmp) / "ckpt").stat().st_size, env_pickle))
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=200_000)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--states", type=int, default=1000, help="states of the generated large problem")
    ap.add_argument("--ckpt-steps", type=int, default=20_000, help="training steps before the checkpoint")
    args = ap.parse_args()

    if not REFERENCE.is_dir():
        print(f"(no reference folder at {REFERENCE}: the reference files are not timed)")
    print("\nparse time (best of %d)" % args.repeat)
    print(f"| {'file':<32} | {'lines':>5} | {'S':>3} | {'A':>2} | {'Obs':>3} | {'ms':>7} |")
    print(f"|{'-' * 34}|{'-' * 7}|{'-' * 5}|{'-' * 4}|{'-' * 5}|{'-' * 9}|")
    for label, lines, S, A, Z, t in parse_table(args.repeat):
        print(f"| {label:<32} | {lines:>5} | {S:>3} | {A:>2} | {Z:>3} | {t * 1e3:>7.2f} |")

    big, info = big_problem(args.states, max(1, min(args.repeat, 3)))
    print(f"\ngenerated problem: {args.states} states, 5 actions, 30 observations (seed 0)")
    targets = {"parse s": 2.0, "model MB (nbytes)": 50.0}
    print(f"| {'quantity':<30} | {'value':>12} | {'target':>8} |")
    print(f"|{'-' * 32}|{'-' * 14}|{'-' * 10}|")
    for k, v in info.items():
        tgt = f"<= {targets[k]:g}" if k in targets else ""
        val = f"{v:,.0f}" if isinstance(v, int) else f"{v:,.2f}"
        print(f"| {k:<30} | {val:>12} | {tgt:>8} |")

    print(f"\nenv steps per second ({args.steps:,} random-action steps)")
    print(f"| {'env':<22} | {'gym.make':>12} | {'unwrapped':>12} | {'x CartPole (make)':>17} |")
    print(f"|{'-' * 24}|{'-' * 14}|{'-' * 14}|{'-' * 19}|")
    results = {}
    makers = {env_id: (lambda env_id=env_id: gym.make(env_id))
              for env_id in ("CartPole-v1", "ibrl/McCallumMaze-v0", "ibrl/Tiger-v0", "ibrl/CheeseMaze-v0")}
    makers[f"generated {args.states}-state"] = lambda: gym.make("ibrl/POMDP-v0", model=big)
    for label, make in makers.items():
        made = make()
        results[label] = (steps_per_second(made, args.steps), steps_per_second(made.unwrapped, args.steps))
        made.close()
    base = results["CartPole-v1"][0]
    for env_id, (m, u) in results.items():
        print(f"| {env_id:<22} | {m:>12,.0f} | {u:>12,.0f} | {m / base:>17.2f} |")

    print(f"\nrun checkpoints on the generated {args.states}-state problem ({args.ckpt_steps:,} training steps, "
          "seed 0; KiB)")
    print(f"| {'agent':<8} | {'instances':>9} | {'chain file':>10} | {'checkpoint':>10} | {'ckpt - chain':>12} | "
          f"{'target':>8} | {'pickled env':>11} |")
    print(f"|{'-' * 10}|{'-' * 11}|{'-' * 12}|{'-' * 12}|{'-' * 14}|{'-' * 10}|{'-' * 13}|")
    for name, held, chain, ck, env_pickle in checkpoint_table(big, args.ckpt_steps):
        ok = "ok" if ck <= chain + 2**20 else "MISSED"
        print(f"| {name:<8} | {held:>9,} | {chain / 1024:>10,.0f} | {ck / 1024:>10,.0f} | "
              f"{(ck - chain) / 1024:>12,.0f} | {ok + ' 1 MiB':>8} | {env_pickle / 1024:>11,.0f} |")


if __name__ == "__main__":
    main()
