"""Cost per step of each metric and of the full agent step, against chain size, on two streams.

    python benchmarks/bench_metrics.py [--sizes 1000 10000 100000 1000000] [--measure 2000]
                                       [--ring-sizes 10000 100000 1000000] [--streams robot ring]

**robot** (``benchmarks/stream.py``): a grid robot with Khepera-shaped
observations; hard matches are rare, few candidates per step.  **ring**
(issue 14): 50 states on a ring, actions 0 = +1, 1 = -1, 2 = stay, the
observation is ``state % 7`` (marked global, so wnnm's key is (action,
observation)), reward 1 at state 0; actions uniform from a seeded
generator.  Heavily aliased: about N/21 instances share the newest one's
key.

For each size N the chain is first filled to N instances with the metric
kept in step (one agent per path, each holding only its path's state, as a
run does), then ``--measure`` further agent steps are timed on copies of
that state: with the top-K path (``agent.metric_state.top_k``, forced on from the first
instance, its kernels compiled first) on the compiled suffix index, and with
the dense path (``agent.use_top_k = False``: ``sparse_scores`` +
``selector.select``).  A default agent takes the dense path until the mean
candidate count per step exceeds ``HardMatchMetric.top_k_after_candidates``
(512), then the top-K path.  Columns: the agent step of each path (µs,
process CPU time, so other load on the machine inflates it less than wall
time), ``touched`` = positions the top-K query looked at per step,
``cand`` = the dense path's candidates (non-zero scores) at the last step,
the brute-force reference (one ``reference_scores`` call, the recursion
walking every candidate's history back, where it finishes within
``--ref-budget``), and bytes per held instance (chain columns plus the
metric's state) for the top-K path (compiled index) and the dense path.
The dense path on the ring is timed only up to ``--dense-max`` (filling it
costs O(N²/21)).

Compare runs only on the same machine; print ``os.getloadavg()`` (the
script does) and run it under ``nice`` when the machine is shared.
"""

from __future__ import annotations

import argparse
import copy
import os
import sys
import time

import gymnasium as gym
import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
from stream import NVEC, make_stream  # noqa: E402

from ibrl.agents import make_agent  # noqa: E402
from ibrl.core import TopKCapable, mark_global_features  # noqa: E402
from ibrl.metrics.top_k_path import HardMatchState  # noqa: E402


def make_ring_stream(n_steps: int, seed: int = 0):
    """Arrays ``(actions, features, rewards)`` of the ring stream; action -1 opens the (single) episode."""
    rng = np.random.default_rng(seed)
    drawn = rng.integers(0, 3, n_steps)
    moves = np.array([1, -1, 0])[drawn]
    moves[0] = 0
    states = np.cumsum(moves) % 50  # the walk starts at state 0
    actions = drawn.astype(np.int64)
    actions[0] = -1
    feats = (states % 7).astype(np.int8).reshape(-1, 1)
    rewards = (states == 0).astype(np.float64)
    return actions, feats, rewards


STREAMS = {
    "robot": (lambda n: make_stream(n, seed=0), lambda: mark_global_features(gym.spaces.MultiDiscrete(NVEC), (0, 1))),
    "ring": (lambda n: make_ring_stream(n, seed=0), lambda: mark_global_features(gym.spaces.Discrete(7), (0,))),
}


def _agent(name, space):
    params = {"metric": {"bandwidth": 1.0}} if name == "kernel" else {}
    agent = make_agent(name, space, gym.spaces.Discrete(3), seed=0, **params)
    # time the top-K path at every size (by default it waits for ~512 candidates a step)
    agent.metric.top_k_after_candidates = 0
    return agent


def _request(agent):
    request = getattr(agent.selector, "top_k_request", None)
    return None if request is None else request()


def _fill(agent, stream, upto, dense: bool, top_k: bool):
    """Grow the agent's chain with the metric kept in step on the paths asked for (no learning: faster, same shape)."""
    actions, feats, rewards = stream
    chain, state, request = agent.chain, agent.metric_state, _request(agent)  # the chain pushes into the state
    for t in range(len(chain), upto):
        if actions[t] < 0:
            chain.begin_episode(feats[t])
        else:
            chain.append(int(actions[t]), feats[t], float(rewards[t]))
        if top_k and request is not None:
            state.top_k(*request)
        if dense:
            state.sparse_scores()


REPEATS = 3


def _time_steps(agent, stream, n, measure, use_top_k):
    """µs of process time per agent step over ``measure`` steps from a copy of ``agent``; also positions touched.

    The steps' inputs are made into Python values first, so the timed loop is
    the agent's ``step`` calls only; the median of :data:`REPEATS` runs, each
    on a fresh copy (one run varies by a few µs with the copy's memory
    layout); the positions touched are counted on another copy, untimed
    (reading the counter costs a few calls per step).
    """
    actions, feats, rewards = stream
    steps = [(_raw(feats[t]), float(rewards[t]), int(actions[t])) for t in range(n, n + measure)]

    def play(count=None):
        """Run the steps on a fresh copy; ``(copy, seconds, positions touched)`` (touched only with ``count``)."""
        probe = copy.deepcopy(agent)
        probe.use_top_k = use_top_k
        probe.learning, probe.greedy, probe._proposed = True, False, 0
        touched = 0
        t0 = time.process_time()
        for obs, reward, action in steps:
            if action < 0:
                probe.begin_episode(obs)
            else:
                probe.step(obs, reward, False, False, executed_action=action)
            if count is not None:
                touched += count(probe)
        return probe, time.process_time() - t0, touched

    timings = []
    for _ in range(REPEATS):  # one copy at a time: at 10^6 instances a copy holds over 100 MB
        probe, seconds, _ = play()
        timings.append(seconds)
    us = sorted(timings)[len(timings) // 2] / measure * 1e6
    _, _, touched = play(lambda p: p.metric_state.top_k_touched() if isinstance(p.metric_state, HardMatchState) else 0)
    return us, touched / measure, probe


def _raw(features):
    """The env's observation for encoded ``features``: the scalar itself for a one-feature (Discrete) stream."""
    return int(features[0]) if features.shape[0] == 1 else features


def _reference_us(agent, budget):
    if budget <= 0:
        return float("nan")
    t0 = time.process_time()
    agent.metric.reference_scores(agent.chain)
    return (time.process_time() - t0) * 1e6


def bench(name, stream_name, sizes, measure, ref_budget, dense_max, ref_max):
    make, space = STREAMS[stream_name]
    stream = make(max(sizes) + measure)
    # two agents on the same stream, each in the state a run on its path has: a bound state keeps up every
    # path it holds on each append, so one agent kept in step on both would time both on every step
    agent, twin = _agent(name, space()), _agent(name, space())
    has_top_k = _request(agent) is not None and isinstance(agent.metric_state, TopKCapable)
    rows = []
    dense_alive = True
    for n in sizes:
        dense = dense_alive and n <= dense_max
        dense_alive = dense
        _fill(agent, stream, n, dense=not has_top_k, top_k=has_top_k)
        if dense and has_top_k:
            _fill(twin, stream, n, dense=True, top_k=False)
        fast_us, touched, fast = _time_steps(agent, stream, n, measure, True)
        fast_ok = has_top_k and fast.metric_state.top is not None
        dense_us, cand, dense_b = float("nan"), -1, float("nan")
        if dense:
            dense_us, _, slow = _time_steps(twin if has_top_k else agent, stream, n, measure, False)
            cand = len(slow.metric_state.sparse_scores()[0])
            dense_b = (slow.chain.nbytes() + slow.metric_state.nbytes() - _index_bytes(slow.metric_state)) / len(slow.chain)
        fast_b = (fast.chain.nbytes() + _index_bytes(fast.metric_state)) / len(fast.chain) if fast_ok else float("nan")
        ref_us = _reference_us(agent, ref_budget) if n <= ref_max else float("nan")
        row = (stream_name, name, n, fast_us if fast_ok else float("nan"), touched, dense_us, cand, ref_us, fast_b,
               dense_b)
        rows.append(row)
        print(_format(row), flush=True)
    return rows


def _calibration_ms():
    """Process time of a fixed pure-Python loop, so tables from differently loaded machines can be scaled."""
    t0 = time.process_time()
    total = 0
    for i in range(1_000_000):
        total += i
    return (time.process_time() - t0) * 1e3


def _index_bytes(state):
    top = getattr(state, "top", None)
    return 0 if top is None else top["index"].nbytes()


HEADER = (f"{'stream':6s} {'agent':6s} {'chain':>9s} {'top-K µs':>9s} {'touched':>8s} {'dense µs':>9s} "
          f"{'cand':>7s} {'reference µs':>13s} {'top-K B/inst':>13s} {'dense B/inst':>13s}")


def _format(row):
    stream, name, n, fast_us, touched, dense_us, cand, ref_us, fast_b, dense_b = row

    def num(x, fmt):
        return f"{x:{fmt}}" if x == x else "—"

    return (f"{stream:6s} {name:6s} {n:>9,d} {num(fast_us, '9.1f'):>9s} {touched:>8.1f} "
            f"{num(dense_us, '9.1f'):>9s} "
            f"{cand if cand >= 0 else '—':>7} {num(ref_us, '13,.0f'):>13s} {num(fast_b, '13.1f'):>13s} {num(dense_b, '13.1f'):>13s}")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sizes", type=int, nargs="+", default=[1_000, 10_000, 100_000, 1_000_000], help="robot stream")
    parser.add_argument("--ring-sizes", type=int, nargs="+", default=[10_000, 100_000, 1_000_000])
    parser.add_argument("--measure", type=int, default=2_000)
    parser.add_argument("--ref-budget", type=float, default=1.0, help="0: skip the reference")
    parser.add_argument("--ref-max", type=int, default=1_000_000, help="largest chain the reference is timed on")
    parser.add_argument("--dense-max", type=int, default=100_000, help="largest ring chain the dense path is filled to")
    parser.add_argument("--agents", nargs="+", default=["nsm", "wnnm"])
    parser.add_argument("--streams", nargs="+", default=["robot", "ring"], choices=sorted(STREAMS))
    args = parser.parse_args(argv)
    print(f"load average at start: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    print(f"calibration: 10^6 pure-Python additions take {_calibration_ms():.0f} ms of process time "
          "(compare with the same line on an idle machine to scale the table)")
    from ibrl.metrics.array_suffix_index import KERNELS

    if not KERNELS.wait():
        print("IBRL_NO_NUMBA=1: the top-K path declines; only the dense path is timed")
    print("µs per agent step (process time); touched = positions the top-K query looked at; cand = non-zero scores")
    print(HEADER)
    rows = []
    for stream_name in args.streams:
        sizes = args.ring_sizes if stream_name == "ring" else args.sizes
        dense_max = args.dense_max if stream_name == "ring" else max(sizes)
        for name in args.agents:
            rows += bench(name, stream_name, sizes, args.measure, args.ref_budget, dense_max, args.ref_max)
    print()
    by = {(r[0], r[1], r[2]): r for r in rows}
    for stream_name in args.streams:
        for name in args.agents:
            lo, hi = by.get((stream_name, name, 10_000)), by.get((stream_name, name, 1_000_000))
            if lo and hi and lo[3] == lo[3] and hi[3] == hi[3]:
                print(f"{stream_name} {name}: top-K agent step at 10^6 / at 10^4 = {hi[3] / lo[3]:.2f}x")
    print(f"load average at end: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")


if __name__ == "__main__":
    main()
