"""Every agent survives a state file exactly: saved after training, loaded, it acts and learns as the original.

For each registry preset, each other registered agent and the boxes the
presets do not use (update rules, policies, encoders, the hard-match top-K
suffix index, the kernel's radius index, MFEC's trees), an agent trained for
some steps is saved with ``agent.save`` and loaded with ``BaseAgent.load``;
then the original and the copy meet the same continued stream (two copies of
the env): every action is the same, and afterwards their whole states (the
chain's Q values included) are equal bit for bit.  Caches of foreign objects
(scipy trees) are not in the file and are rebuilt on load.
"""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest

import ibrl
from ibrl.agents import InstanceAgent, make_agent
from ibrl.agents.base import BaseAgent
from ibrl.agents.mfec import ECTable
from ibrl.agents.presets import PRESETS
from ibrl.core.registry import ESTIMATORS, METRICS, POLICIES, UPDATES
from ibrl.core.state_io import encode
from ibrl.experiment.build import make_env
from ibrl.metrics import kdtree


def instance(space_env, metric, update, policy="epsilon_greedy", estimator="weighted_mean", pool="global",
             metric_params=None, **agent):
    env = space_env
    return InstanceAgent(env.observation_space, env.action_space, metric=METRICS.get(metric)(**(metric_params or {})),
                         selector=ibrl.agents.TopKSelector(k=4, pool=pool), estimator=ESTIMATORS.get(estimator)(),
                         update=UPDATES.get(update)(), policy=POLICIES.get(policy)(),
                         seed=3, **agent)


def khepera(**kw):
    return make_env("ibrl/KheperaLight-v0", **kw)


CASES = {
    **{f"preset {name} (maze)": (lambda name=name: make_env("ibrl/CheeseMaze-v0"), name, {}) for name in PRESETS},
    "preset kernel (continuous khepera)": (lambda: khepera(obs_mode="continuous"), "kernel", {}),
    "nsm top-K suffix index": (lambda: make_env("ibrl/McCallumMaze-v0"), "nsm", {}),
    "wnnm (khepera)": (khepera, "wnnm", {}),
    "tabular_q": (khepera, "tabular_q", {}),
    "window_q": (khepera, "window_q", {"k": 2}),
    "random": (khepera, "random", {}),
    "pose_q": (khepera, "pose_q", {}),
    "mfec (continuous khepera)": (lambda: khepera(obs_mode="continuous"), "mfec", {"capacity": 150}),
    "usm (cheese maze)": (lambda: make_env("ibrl/CheeseMaze-v0"), "usm", {"min_samples": 4, "check_interval": 10}),
    "tabular_q obs_bins (continuous)": (lambda: khepera(obs_mode="continuous"), "tabular_q", {"obs_bins": 4}),
}
INSTANCE_CASES = {
    "wnnm_replay + softmax": dict(metric="wnnm", update="wnnm_replay", policy="softmax"),
    "wnnm_lambda + novelty": dict(metric="wnnm", update="wnnm_lambda", policy="novelty"),
    "nsm + q update, per-action pools, capacity": dict(metric="nsm", update="q", estimator="uniform_mean",
                                                       pool="per_action", capacity=120),
    "hamming": dict(metric="hamming", update="wnnm"),
    "rbf robust scale (continuous)": dict(metric="rbf", update="wnnm", obs_scale="robust", continuous=True),
    "nsm obs_bins (continuous)": dict(metric="nsm", update="nsm", obs_bins=3, obs_bins_warmup=50, continuous=True),
}


def drive(agent, env, steps: int, seed=None) -> list[int]:
    """Run ``agent`` on ``env`` for ``steps`` steps (a fresh episode at each end); the actions it chose."""
    actions = []
    obs, info = env.reset(seed=seed)
    action = agent.begin_episode(obs, info=info)
    for _ in range(steps):
        obs, reward, terminated, truncated, info = env.step(action)
        actions.append(int(action))
        if terminated or truncated:
            agent.step(obs, reward, terminated, truncated, None, info=info)
            obs, info = env.reset()
            action = agent.begin_episode(obs, info=info)
        else:
            action = agent.step(obs, reward, terminated, truncated, None, info=info)
    return actions


def state_of(agent) -> tuple[str, dict]:
    doc, arrays = encode(agent, "agent")
    return json.dumps(doc, sort_keys=True), {k: (v.dtype.str, v.shape, v.tobytes()) for k, v in arrays.items()}


def check_round_trip(agent, env, tmp_path, train: int = 250, more: int = 150):
    # the index's "auto" backend answers by brute force until the tree kernels finish compiling in the background,
    # then builds its trees: let that switch happen before, not between the two drives compared below (their
    # answers are the same either way, but the trees it keeps are part of the state compared)
    kdtree.KERNELS.wait()
    drive(agent, env, train, seed=0)
    path = tmp_path / "agent.ibrl"
    agent.save(path)
    loaded = BaseAgent.load(path)
    assert type(loaded) is type(agent)
    twin_env = copy.deepcopy(env)  # the same continued stream for both
    assert state_of(loaded) == state_of(agent)
    assert drive(loaded, twin_env, more) == drive(agent, env, more)
    assert state_of(loaded) == state_of(agent)  # Q values, chain, metric and RNG states: all equal
    return loaded


@pytest.mark.parametrize("case", list(CASES))
def test_every_registered_agent_round_trips_and_continues_identically(tmp_path, case):
    make, name, params = CASES[case]
    env = make()
    agent = make_agent(name, env.observation_space, env.action_space, seed=3, **params)
    if case == "nsm top-K suffix index":
        agent.metric.top_k_after_candidates = 0  # the top-K path from the first step (no waiting for aliasing)
    loaded = check_round_trip(agent, env, tmp_path)
    if case == "nsm top-K suffix index":
        assert loaded.metric_state.top is not None  # the suffix index was in the file


@pytest.mark.parametrize("case", list(INSTANCE_CASES))
def test_instance_agent_boxes_round_trip_and_continue_identically(tmp_path, case):
    params = dict(INSTANCE_CASES[case])
    env = khepera(obs_mode="continuous") if params.pop("continuous", False) else khepera()
    check_round_trip(instance(env, **params), env, tmp_path)


def test_phototaxis_agent_and_the_reflex_arbiter_round_trip(tmp_path):
    from ibrl.core.arbiter import Arbiter
    from ibrl.core.persistence import load_state, save_state
    from ibrl.envs.khepera.behaviours import Phototaxis, ReflexAvoidance

    env = khepera()
    agent = ibrl.agents.BehaviourAgent(env.observation_space, env.action_space, behaviour=Phototaxis())
    check_round_trip(agent, env, tmp_path)
    arbiter = Arbiter([ReflexAvoidance()], reflex_penalty=-1.0)
    arbiter.activations["reflex"] = 7
    save_state(tmp_path / "arbiter", arbiter, kind="test")
    back, _ = load_state(tmp_path / "arbiter", kind="test")
    assert back.activations == arbiter.activations and back.reflex_penalty == -1.0
    assert [type(layer) for layer in back.layers] == [ReflexAvoidance]


def test_mfec_tree_is_rebuilt_exactly_with_dirty_rows_and_ties(tmp_path):
    """An LRU table past its capacity (overwritten rows are dirty) gives the same neighbours after a round trip."""
    rng = np.random.default_rng(0)
    table = ECTable(dim=2, capacity=64, tail=20, growth=4.0)
    for clock in range(300):  # integer grid points: many equal distances; 144 keys evict from 64 rows
        table.write(rng.integers(0, 12, 2).astype(float), float(rng.random()), clock)
        table.knn(rng.integers(0, 12, 2).astype(float), 5)
    dirty = table._n_dirty
    assert table._blocks.blocks and dirty > 0  # trees built, and rows overwritten since
    from ibrl.core.persistence import load_state, save_state

    save_state(tmp_path / "table", table, kind="test")
    back, _ = load_state(tmp_path / "table", kind="test")
    for _ in range(50):
        key = rng.integers(0, 12, 2).astype(float)
        for k in (1, 5, 11):
            rows, sq = table.knn(key, k)
            rows2, sq2 = back.knn(key, k)
            assert rows.tolist() == rows2.tolist() and sq.tobytes() == sq2.tobytes()
    assert back._n_dirty == dirty  # the queries ran on trees of the same blocks, not on a fresh rebuild


@pytest.mark.parametrize("keys", [
    [(-1, b"\x06", 0.0), (2, b"\x01", -1.0), (1, b"\x1b", -0.0)],  # NSM: action, features, reward
    [(0, ()), (1, ())],  # WNNM without global features
    [(0, (1, 2)), (2, (3, -4))],  # WNNM: action, global features
    [(0, (1, 2), 0.5), (2, (3, 4), 1.5)],
    [(0, b"ab"), (1, b"c")],  # bytes of different widths: kept as a list
    [],
])
def test_hard_match_index_keys_pack_and_unpack_exactly(keys):
    from ibrl.metrics.hard_match import _pack_keys, _unpack_keys

    back = _unpack_keys(_pack_keys(keys))
    assert back == keys and [tuple(map(type, k)) for k in back] == [tuple(map(type, k)) for k in keys]
    assert [str(k) for k in back] == [str(k) for k in keys]  # -0.0 stays -0.0
