"""Per-step cost on continuous observations: indexed rbf, mfec and binned nsm beside their brute-force references.

    python benchmarks/bench_continuous.py [--sizes 1000 10000 100000] [--steps 2000] [--backend auto]
                                          [--structures NAME ...]

A CartPole-v1 stream (random actions, episodes reset as they end, seed 0),
encoded once up front (the encoder's cost is not the structure's), fills
each structure to N instances, then ``--steps`` more steps are timed (CPU
time of this process, so a shared machine's other jobs count less):

* ``rbf``: chain append + ``sparse_scores`` of :class:`~ibrl.metrics.RBFMetric`
  (defaults) on robustly scaled features (``ScalingEncoder``), against its
  ``reference_scores``: the metric's own definition evaluated over every
  stored instance, vectorised over them in numpy (one pass per history
  step, ``horizon`` 1 by default);
* ``mfec``: one step of :class:`~ibrl.agents.MFECAgent`'s tables holding N
  stored states *per action*, with the agent's own defaults (``k`` = 21
  nearest neighbours, raw observations): the neighbours of both actions
  plus the mean of their values, plus one write (the amortised
  episode-end update), against a brute-force kNN: squared distances to
  every stored row in one numpy expression (``((keys - key) ** 2).sum(1)``;
  an ``einsum`` over the rows is about 1.7x faster on a 2-core x86 VM, so
  the speed-up against that brute force is about 1.7x lower) and an
  ``argpartition``;
* ``nsm binned``: append + ``sparse_scores`` of NSM on 8-level binned
  features, against its ``reference_scores``;
* ``window_rbf w=2``: append + ``sparse_scores`` of
  :class:`~ibrl.metrics.WindowRBFMetric` (defaults, ``window`` 2: a
  12-wide point per instance, in the running robust units of its own; its
  reach shrinks as ``shrink="auto"`` = 1 / 12) on the raw features,
  against its ``reference_scores`` (every window rebuilt from the chain,
  one kernel pass); ``window_rbf w=2 fixed`` is the same with a fixed
  reach (``shrink=0``, the default before), whose candidates grow with N,
  and ``window_rbf w=2 s=1/6`` and ``s=1/4`` with a faster-shrinking
  reach (``metric.shrink=0.1667``, ``0.25``: fewer candidates, other
  neighbours, so other results; see the continuous results page);
* ``mfec w=2``: as ``mfec``, with the keys of ``agent.window=2`` (window
  points, 12 wide), the per-step window embedding included in the timed step;
* ``rbf +select`` and ``window_rbf w=2 +select``: what the ``kernel`` and
  ``window_kernel`` presets' step asks of its metric, the neighbours (K = 21
  per next action): the bound state's exact ``top_k`` shortcut where it
  has one (``window_rbf``'s), else ``sparse_scores`` and the selection
  (``rbf``'s); ``cands`` is then the neighbours returned.

``--structures`` times only the structures named (the ratios then need
each windowed one's unwindowed partner: ``rbf`` for ``window_rbf ...``,
``mfec`` for ``mfec w=2``).

Where a metric's candidates are counted (``cands``: the mean number of
ids a step returns), the cost of the radius query follows them: the
index's work is about proportional to the candidates within reach.

The last table gives the issue's ratios (targets: windowed <= 2x
unwindowed at N = 10^5, growth 10^4 -> 10^5 <= 2x): windowed against
unwindowed step cost at each N, and each structure's growth between
successive sizes.

The fast path's index builds its trees as the chain grows (blocks merged
geometrically), so the timed steps include the builds that fall in them;
the window is long enough for the small ones, while the rare large merge
(about every N/4 steps) adds about a µs per step amortised.  References
are timed on ``--ref-steps`` steps, each asked of the timed metric itself
(``window_rbf``'s reads the units of its bound state; a fresh metric would
replay the chain first), so a reference step includes one fast step.  The table gives µs per step and the
speed-up reference / fast; timings depend on the machine and its load:
compare rows of one run.
"""

from __future__ import annotations

import argparse
import inspect
import time

import gymnasium
import numpy as np

from ibrl.agents.mfec import ECTable, MFECAgent
from ibrl.core import InstanceChain
from ibrl.core.protocols import TopKCapable
from ibrl.core.selection import select_top_k
from ibrl.core.encoders import make_encoder
from ibrl.metrics import NSMMetric, RBFMetric, WindowRBFMetric
from ibrl.metrics.window_embedding import WindowEmbedding
from ibrl.metrics import kdtree
from ibrl.metrics.neighbour_index import BACKENDS, resolve_backend


def cartpole_stream(n: int, seed: int = 0):
    """``(action or None, raw observation)`` for ``n`` steps of random CartPole play."""
    env = gymnasium.make("CartPole-v1")
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    items = [(None, obs)]
    while len(items) < n:
        action = int(rng.integers(2))
        obs, _, term, trunc, _ = env.step(action)
        items.append((action, obs))
        if term or trunc:
            obs, _ = env.reset()
            items.append((None, obs))
    return env.observation_space, items[:n]


def _feed(chain, item):
    action, feats = item
    if action is None:
        chain.begin_episode(feats)
    else:
        chain.append(action, feats, 1.0)


def _selection(metric, chain):
    """The presets' neighbours of the newest instance (K = 21 per action): the state's exact top-K shortcut, else a selection."""
    state = metric.bound_to(chain)
    if isinstance(state, TopKCapable) and (nb := state.top_k(21, "per_action")) is not None:
        return nb.flat()[0]
    return select_top_k(chain, *state.sparse_scores(), 21, "per_action").flat()[0]


def bench_metric(metric_factory, encoder_kwargs, n, steps, ref_steps, space, stream, select=False):
    encoder = make_encoder(space, **encoder_kwargs)
    ask = _selection if select else (lambda metric, chain: metric.sparse_scores(chain)[0])
    items = [(action, encoder.encode(obs)) for action, obs in stream[: n + steps + ref_steps]]
    chain = InstanceChain(4, 2, feature_dtype=encoder.dtype, feature_levels=encoder.feature_levels)
    metric = metric_factory()
    for item in items[:n]:
        _feed(chain, item)
        ask(metric, chain)  # the agent asks after every append
    candidates = 0
    start = time.process_time()
    for item in items[n : n + steps]:
        _feed(chain, item)
        candidates += ask(metric, chain).shape[0]
    fast = (time.process_time() - start) / steps
    # the same metric: its reference reads the units of its bound state (window_rbf's running scale; a fresh
    # metric would replay the chain to reach them), and that state still takes each append (one fast step each)
    start = time.process_time()
    for item in items[n + steps : n + steps + ref_steps]:
        _feed(chain, item)
        metric.reference_scores(chain)
    return fast, (time.process_time() - start) / ref_steps, candidates / steps


def _mfec_defaults():
    """``(k, obs_scale)``: what ``MFECAgent`` (and ``agent=mfec``) uses unless told otherwise."""
    params = inspect.signature(MFECAgent.__init__).parameters
    return params["k"].default, params["obs_scale"].default


def _window_keys(stream, window, upto):
    """Raw windows of the stream's first ``upto`` instances and the embedding (scale settled on them)."""
    emb = WindowEmbedding(4, 2, window=window)
    raws, recent = [], []
    for action, obs in stream[:upto]:
        recent = ([] if action is None else recent)
        recent.insert(0, (np.asarray(obs, dtype=np.float64), -1 if action is None else action))
        del recent[window:]
        raw = emb.raw(np.stack([r[0] for r in recent]), np.array([r[1] for r in recent]), np.zeros(len(recent)))
        emb.observe(raw)
        raws.append(raw)
    return emb, np.stack(raws)


def bench_mfec(n, steps, ref_steps, space, stream, backend, window=1):
    k, obs_scale = _mfec_defaults()
    if window > 1:
        emb, raws = _window_keys(stream, window, n + steps + ref_steps)
        keys = emb.points(raws)
    else:
        encoder = make_encoder(space, obs_scale=obs_scale)
        keys = np.stack([encoder.encode(obs) for _, obs in stream])
    rng = np.random.default_rng(1)
    tables = [ECTable(keys.shape[1], n + steps + 1, backend=backend) for _ in range(2)]
    for a, table in enumerate(tables):
        for i, key in enumerate(keys[:n] + 1e-9 * a):
            table.write(key, float(rng.normal()), i)
        table.knn(keys[0], k)  # builds the tree, as the running agent has
    probes = keys[n : n + steps]
    if window > 1:
        recent_obs = [np.stack([raws[n + j, :4], raws[n + j - 1, :4]]) for j in range(steps)]
        recent_actions, zeros = np.array([0, 1]), np.zeros(2)
    start = time.process_time()
    for j, key in enumerate(probes):
        if window > 1:  # the agent's per-step embedding (its cost; the key itself was computed above)
            emb.points(emb.raw(recent_obs[j], recent_actions, zeros))
        for table in tables:
            table.values[table.neighbours(key, k)].mean()  # as MFECAgent.values_of
        tables[j % 2].write(key, 1.0, n + j)
    fast = (time.process_time() - start) / steps
    start = time.process_time()
    for key in probes[:ref_steps]:
        for table in tables:
            sq = ((table.keys[: table.size] - key) ** 2).sum(axis=1)
            table.values[np.argpartition(sq, k)[:k]].mean()
    return fast, (time.process_time() - start) / ref_steps, None  # k neighbours per table, not candidates


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[1_000, 10_000, 100_000])
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--ref-steps", type=int, default=10)
    parser.add_argument("--backend", default="auto", choices=list(BACKENDS))
    parser.add_argument("--structures", nargs="+", default=None, help="time only these rows (default: all)")
    args = parser.parse_args()
    total = max(args.sizes) + args.steps + args.ref_steps + 10
    space, stream = cartpole_stream(total)
    RBFMetric.index_backend = WindowRBFMetric.index_backend = args.backend
    if args.backend != "brute":
        kdtree.KERNELS.wait()  # time the trees, not the brute-force answers a run gives while they compile
    bench_metric(RBFMetric, {"obs_scale": "robust"}, 300, 10, 1, space, stream)  # warms the index up

    def window(**params):
        return lambda n: bench_metric(lambda: WindowRBFMetric(window=2, **params), {}, n, args.steps, args.ref_steps,
                                      space, stream)

    benches = {
        "rbf": lambda n: bench_metric(RBFMetric, {"obs_scale": "robust"}, n, args.steps, args.ref_steps, space, stream),
        "mfec": lambda n: bench_mfec(n, args.steps, args.ref_steps, space, stream, args.backend),
        "nsm binned": lambda n: bench_metric(NSMMetric, {"obs_bins": 8}, n, args.steps, args.ref_steps, space, stream),
        "rbf +select": lambda n: bench_metric(RBFMetric, {"obs_scale": "robust"}, n, args.steps, args.ref_steps, space,
                                              stream, select=True),
        "window_rbf w=2": window(),
        "window_rbf w=2 +select": lambda n: bench_metric(lambda: WindowRBFMetric(window=2), {}, n, args.steps,
                                                         args.ref_steps, space, stream, select=True),
        "window_rbf w=2 fixed": window(shrink=0.0),
        "window_rbf w=2 s=1/6": window(shrink=0.1667),
        "window_rbf w=2 s=1/4": window(shrink=0.25),
        "mfec w=2": lambda n: bench_mfec(n, args.steps, args.ref_steps, space, stream, args.backend, 2),
    }
    chosen = args.structures or list(benches)
    unknown = sorted(set(chosen) - set(benches))
    if unknown:
        parser.error(f"unknown structures {unknown}; choose from {list(benches)}")
    rows = [(name, n, *benches[name](n)) for n in args.sizes for name in benches if name in chosen]
    print(f"backend {args.backend} ({resolve_backend(args.backend)}); µs per step (CartPole-v1 stream, "
          f"{args.steps} timed steps, {args.ref_steps} reference steps)")
    print(f"{'structure':<20} {'N':>8} {'fast µs':>10} {'reference µs':>14} {'speed-up':>9} {'cands':>8}")
    for name, n, fast, ref, cands in rows:
        count = f"{cands:>8.0f}" if cands is not None else f"{'-':>8}"
        print(f"{name:<20} {n:>8} {fast * 1e6:>10.1f} {ref * 1e6:>14.1f} {ref / fast:>8.0f}x {count}")
    fast = {(name, n): f for name, n, f, _, _ in rows}
    sizes = sorted(set(args.sizes))
    print("\nthe issue's ratios (fast paths; targets: windowed / unwindowed <= 2x at N = 10^5, growth 10^4 -> 10^5 <= 2x)")
    steps = [f"{a}->{b}" for a, b in zip(sizes, sizes[1:])]
    print(f"{'structure':<20} " + " ".join(f"{'µs N=' + str(n):>12}" for n in sizes)
          + " " + " ".join(f"{'growth ' + s:>20}" for s in steps) + " " + " ".join(f"{'/ plain N=' + str(n):>16}" for n in sizes))
    for name, plain in (("rbf", None), ("window_rbf w=2", "rbf"), ("rbf +select", None),
                        ("window_rbf w=2 +select", "rbf +select"), ("window_rbf w=2 fixed", "rbf"),
                        ("window_rbf w=2 s=1/6", "rbf"), ("window_rbf w=2 s=1/4", "rbf"), ("mfec", None),
                        ("mfec w=2", "mfec")):
        if name not in chosen:
            continue
        cost = " ".join(f"{fast[(name, n)] * 1e6:>12.1f}" for n in sizes)
        growth = " ".join(f"{fast[(name, b)] / fast[(name, a)]:>19.2f}x" for a, b in zip(sizes, sizes[1:]))
        ratio = " ".join(f"{fast[(name, n)] / fast[(plain, n)]:>15.2f}x" if plain in chosen else f"{'':>16}"
                         for n in sizes)
        print(f"{name:<20} {cost} {growth} {ratio}")


if __name__ == "__main__":
    main()
