"""Cost of ``agent.predict`` with a rollout state against chain size, beside ``frozen_copy()`` + one step.

    python benchmarks/bench_predict.py [--sizes 1000 10000 100000] [--measure 1000] [--agents nsm wnnm usm window_q]

On ``bench_metrics.py``'s **robot** stream (Khepera-shaped observations),
each agent is filled to N instances by its own learning steps; then:

* ``predict µs``: ``agent.predict(obs, state, reward=..., executed_action=...)``
  for ``--measure`` further steps of the stream, one rollout state (what a
  ``predict`` loop and ``ibrl.evaluate`` cost per step; the memory is
  frozen, nothing is stored);
* ``new state µs``: ``agent.predict(obs)`` with ``state=None`` (a new state
  and its first call; for a hard-match agent on its top-K path this builds
  the query's hash index once per memory state, O(N));
* ``copy+step µs``: ``agent.frozen_copy()`` followed by one step, what the
  old ``predict`` cost per call (O(N): the copy), timed on a few calls;
* ``ratio``: copy+step / predict.

Process time, median of three runs.  Compare runs only on the same machine
(the script prints ``os.getloadavg()``); run it under ``nice`` when the
machine is shared.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import gymnasium as gym

sys.path.insert(0, os.path.dirname(__file__))
from bench_metrics import STREAMS, _raw  # noqa: E402

from ibrl.agents import make_agent  # noqa: E402

REPEATS = 3
COPY_CALLS = 5  # frozen_copy() + step calls timed per size (each is O(N))


def _steps(stream, lo, hi):
    actions, feats, rewards = stream
    return [(_raw(feats[t]), float(rewards[t]), int(actions[t])) for t in range(lo, hi)]


def _fill(agent, steps):
    for obs, reward, action in steps:
        if action < 0:
            agent.begin_episode(obs)
        else:
            agent.step(obs, reward, False, False, executed_action=action)


def _median(samples):
    return sorted(samples)[len(samples) // 2]


def _predict_us(agent, steps):
    """µs per ``predict`` call along ``steps`` (one state; the stream's action as the executed one)."""
    timings = []
    for _ in range(REPEATS):
        state = None
        t0 = time.process_time()
        for obs, reward, action in steps:
            if state is None or action < 0:
                _, state = agent.predict(obs, state, episode_start=True)
            else:
                agent.predict(obs, state, reward=reward, executed_action=action)
        timings.append((time.process_time() - t0) / len(steps) * 1e6)
    return _median(timings)


def _new_state_us(agent, obs):
    timings = []
    for _ in range(REPEATS):
        state = getattr(agent, "metric_state", None)
        if state is not None:  # the query's hash index is built once per memory state: time that build too
            state.__dict__.pop("_query_cache", None)
        t0 = time.process_time()
        agent.predict(obs)
        timings.append((time.process_time() - t0) * 1e6)
    return _median(timings)


def _copy_step_us(agent, steps):
    """µs per ``frozen_copy()`` + one step (the old ``predict``), over :data:`COPY_CALLS` calls."""
    timings = []
    for obs, reward, action in steps[:COPY_CALLS]:
        t0 = time.process_time()
        clone = agent.frozen_copy()
        if action < 0 or clone._proposed is None:
            clone.begin_episode(obs)
        else:
            clone.step(obs, reward, False, False, executed_action=action)
        timings.append((time.process_time() - t0) * 1e6)
    return _median(timings)


def bench(names, sizes, measure):
    make, space = STREAMS["robot"]
    stream = make(max(sizes) + measure)
    agents = {}
    for name in names:
        agents[name] = make_agent(name, space(), gym.spaces.Discrete(3), seed=0)
    filled = 0
    for n in sizes:
        fill = _steps(stream, filled, n)
        for agent in agents.values():
            _fill(agent, fill)
        filled = n
        timed = _steps(stream, n, n + measure)
        for name, agent in agents.items():
            first = next(obs for obs, _, _ in timed)
            row = (name, n, _predict_us(agent, timed), _new_state_us(agent, first), _copy_step_us(agent, timed))
            print(f"{row[0]:9s} {row[1]:>9d} {row[2]:>11.1f} {row[3]:>13.1f} {row[4]:>13.1f} {row[4] / row[2]:>8.1f}x",
                  flush=True)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", nargs="+", type=int, default=[1_000, 10_000, 100_000])
    parser.add_argument("--measure", type=int, default=1_000)
    parser.add_argument("--agents", nargs="+", default=["nsm", "wnnm", "usm", "window_q"])
    args = parser.parse_args(argv)
    print(f"load average {os.getloadavg()}; µs per call (process time)")
    print(f"{'agent':9s} {'chain':>9s} {'predict µs':>11s} {'new state µs':>13s} {'copy+step µs':>13s} {'ratio':>9s}")
    bench(args.agents, args.sizes, args.measure)


if __name__ == "__main__":
    main()
