"""Run checkpoints (ibrl.experiment.checkpoint): contents, integrity, envs that cannot be stored exactly."""

from __future__ import annotations

import threading

import gymnasium as gym
import numpy as np
import pytest
from hydra import compose, initialize_config_module
from hydra.core.global_hydra import GlobalHydra

from ibrl.core.errors import ChainFormatError
from ibrl.core.persistence import save_chain, save_state
from ibrl.experiment import checkpoint as ckpt
from ibrl.experiment.app import execute
from ibrl.experiment.run import run
from ibrl.experiment.training import TIMING_KEYS
from tests.helpers import same, through_a_file


def make_cfg(*overrides):
    GlobalHydra.instance().clear()
    with initialize_config_module("ibrl.conf", version_base="1.3"):
        return compose("config", overrides=["train.progress=false", "train.log_interval=0", "output.plots=false",
                                            *overrides])


KHEPERA = ["env=khepera", "env.max_episode_steps=80", "train.steps=200", "train.eval_interval=0",
           "train.checkpoint_interval=100", "eval.max_steps=10"]


def test_checkpoint_holds_agent_env_arbiter_and_counters(tmp_path):
    run(make_cfg(*KHEPERA, "train.stop_at=130"), tmp_path)
    payload, meta = ckpt.load_checkpoint(tmp_path / ckpt.FILENAME)
    assert meta["step"] == 130 and meta["episode"] == 1
    state = payload["state"]
    assert state.step == 130 and state.episode == 1 and state.in_episode and state.ep_length == 50
    assert [r["step"] for r in state.episode_rows] == [80]
    agent = payload["agent"]
    assert len(agent.chain) == 130 + 2  # one first instance per episode
    env = payload["env"]  # the env's dynamic state, not the env: mid-episode pose and counters travel
    assert env["exact"] and [layer["class"] for layer in env["layers"]][-1] == "KheperaLightEnv"
    assert env["layers"][-1]["state"]["steps"] == 50 and env["layers"][0]["state"]["_elapsed_steps"] == 50
    assert set(payload["arbiter"].activations) == {"reflex", "learner"}
    assert payload["config"]["train"]["steps"] == 200
    assert isinstance(agent.policy.get_state(), dict)


def test_corrupted_or_truncated_checkpoint_is_refused(tmp_path):
    run(make_cfg(*KHEPERA, "train.stop_at=100"), tmp_path)
    path = tmp_path / ckpt.FILENAME
    raw = bytearray(path.read_bytes())
    raw[-10] ^= 0xFF
    bad = tmp_path / "bad.ckpt"
    bad.write_bytes(bytes(raw))
    with pytest.raises(ChainFormatError, match="checksum mismatch"):
        ckpt.load_checkpoint(bad)
    bad.write_bytes(bytes(raw[: len(raw) // 2]))
    with pytest.raises(ChainFormatError, match="truncated"):
        ckpt.load_checkpoint(bad)
    with pytest.raises(ChainFormatError, match="no such file"):
        ckpt.load_checkpoint(tmp_path / "missing.ckpt")


def test_checkpoint_writes_are_atomic_no_temp_files_left(tmp_path):
    run(make_cfg(*KHEPERA), tmp_path)
    assert not [p.name for p in tmp_path.iterdir() if p.name.endswith(".tmp")]


class UnpicklableEnv(gym.Env):
    """Holds a lock (cannot be pickled), like an env with a simulator handle."""

    observation_space = gym.spaces.Discrete(4)
    action_space = gym.spaces.Discrete(2)

    def __init__(self, max_episode_steps: int = 25):
        self.max_episode_steps = max_episode_steps
        self.lock = threading.Lock()

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return int(self.np_random.integers(4)), {}

    def step(self, action):
        self.t += 1
        return int(self.np_random.integers(4)), float(action), False, self.t >= self.max_episode_steps, {}


if "ibrl_test/Unpicklable-v0" not in gym.registry:
    gym.register("ibrl_test/Unpicklable-v0", entry_point=UnpicklableEnv)


def test_an_env_holding_a_foreign_object_keeps_its_rng_state_and_resumes_at_an_episode(tmp_path, caplog):
    over = ["env=gym", "env.id=ibrl_test/Unpicklable-v0", "agent=tabular_q", "arbiter=none", "train.steps=100",
            "train.eval_interval=0", "train.checkpoint_interval=50", "eval.episodes=2"]
    run(make_cfg(*over, "train.stop_at=50"), tmp_path)
    payload, _ = ckpt.load_checkpoint(tmp_path / ckpt.FILENAME)
    assert not payload["env"]["exact"] and "env.UnpicklableEnv.lock: a _thread.lock" in payload["env"]["why"]
    assert payload["env"]["np_random"].bit_generator.state["bit_generator"] == "PCG64"
    metrics = execute(make_cfg(f"resume={tmp_path}"), tmp_path / "x", [f"resume={tmp_path}"])
    assert metrics["train_steps"] == 100
    assert "fresh episode" in caplog.text


# ------------------------------------------------------------ env dynamic state
def continues_bit_for_bit(make, actions, tmp_path, every: int, ahead: int = 12) -> int:
    """Snapshot ``make()``'s dynamic state every ``every`` steps, restore it into a fresh env, compare ``ahead`` steps.

    Returns how many snapshots were compared.
    """
    env = make()
    env.reset(seed=1)
    snapshots, outputs = {}, []
    for t, a in enumerate(actions):
        if t % every == 0 and t + ahead <= len(actions):
            snapshots[t] = through_a_file(env.get_dynamic_state(), tmp_path)
        outputs.append(env.step(int(a)))
    for t, state in snapshots.items():
        fresh = make()
        fresh.set_dynamic_state(state)
        assert same([fresh.step(int(a)) for a in actions[t:t + ahead]], outputs[t:t + ahead]), f"from step {t}"
    return len(snapshots)


def test_khepera_dynamic_state_continues_bit_for_bit_through_collisions_and_noise(tmp_path):
    from ibrl.envs.khepera import KheperaLightEnv

    make = lambda: KheperaLightEnv(motor_noise=0.05, sensor_noise=0.02, max_episode_steps=None)  # noqa: E731
    actions = np.random.default_rng(0).choice(3, size=400, p=[0.8, 0.1, 0.1])
    probe = make()
    probe.reset(seed=1)
    assert sum(probe.step(int(a))[4]["collision"] for a in actions) > 50  # the walk keeps touching walls
    assert continues_bit_for_bit(make, actions, tmp_path, every=3) > 100
    state = make().get_dynamic_state()  # before any reset: nothing to replay
    fresh = make()
    fresh.set_dynamic_state(state)
    assert fresh._physics is None


def test_khepera_refuses_a_state_from_another_room(tmp_path):
    from ibrl.core.errors import ConfigError
    from ibrl.envs.khepera import KheperaLightEnv

    env = KheperaLightEnv(motor_noise=0.05)
    env.reset(seed=3)
    for _ in range(30):
        env.step(0)
    state = through_a_file(env.get_dynamic_state(), tmp_path)
    with pytest.raises(ConfigError, match="replaying the episode's moves ends at"):
        KheperaLightEnv(room="shadow", motor_noise=0.05).set_dynamic_state(state)


def big_pomdp_file(tmp_path, n_states: int) -> str:
    from ibrl.envs.pomdp import write_pomdp
    from ibrl.envs.pomdp.generate import random_sparse_model

    path = tmp_path / f"big{n_states}.POMDP"
    path.write_text(write_pomdp(random_sparse_model(n_states, 5, 30, seed=0)))
    return str(path)


def test_pomdp_dynamic_state_continues_bit_for_bit_and_holds_no_model(tmp_path):
    from ibrl.envs.pomdp import POMDPEnv

    path = big_pomdp_file(tmp_path, 200)
    make = lambda: POMDPEnv(path=path, max_episode_steps=0)  # noqa: E731
    actions = np.random.default_rng(0).integers(0, 5, 300)
    assert continues_bit_for_bit(make, actions, tmp_path, every=7) > 30
    save_state(tmp_path / "s", make().get_dynamic_state(), kind="test")
    assert (tmp_path / "s").stat().st_size < 2048  # a few numbers and a generator, not the model


CHECKPOINT_SLACK = 64 * 1024  # config, run state, env state, JSON of the small components


@pytest.mark.slow
def test_large_generated_pomdp_resumes_exactly_from_a_small_checkpoint(tmp_path):
    path = big_pomdp_file(tmp_path, 1000)
    over = ["env=pomdp_file", f"env.path={path}", "agent=nsm", "arbiter=none", "train.steps=4000",
            "train.eval_interval=2000", "train.checkpoint_interval=1000", "eval.episodes=2", "eval.max_steps=50",
            "env.max_episode_steps=500"]
    whole = run(make_cfg(*over), tmp_path / "whole")
    run(make_cfg(*over, "train.stop_at=2500"), tmp_path / "split")
    payload, _ = ckpt.load_checkpoint(tmp_path / "split" / ckpt.FILENAME)
    agent = payload["agent"]
    save_chain(agent.chain, tmp_path / "chain")
    chain_bytes = (tmp_path / "chain").stat().st_size
    checkpoint_bytes = (tmp_path / "split" / ckpt.FILENAME).stat().st_size
    held = len(agent.chain)
    # the bound (docs/reliability.md): the chain's own file + at most 16 bytes per held instance for the
    # metric's index and the true-state diagnostics + a few KiB; the parsed model is not in it
    assert checkpoint_bytes <= chain_bytes + 16 * held + CHECKPOINT_SLACK, (checkpoint_bytes, chain_bytes, held)
    from ibrl.envs.pomdp import load_pomdp

    assert load_pomdp(path).nbytes > 10 * (checkpoint_bytes - chain_bytes)  # what a pickled env would carry
    resumed = execute(make_cfg(f"resume={tmp_path / 'split'}"), tmp_path / "x", [f"resume={tmp_path / 'split'}"])
    assert {k: v for k, v in resumed.items() if k not in TIMING_KEYS} == \
        {k: v for k, v in whole.items() if k not in TIMING_KEYS}
    for name in ("episodes.csv", "evaluations.csv"):
        assert (tmp_path / "split" / name).read_text() == (tmp_path / "whole" / name).read_text()


def test_a_checkpoint_of_an_older_ibrl_is_refused_with_one_line(tmp_path):
    import pickle

    from ibrl.core.persistence import write_container

    run(make_cfg("env=tiger", "agent=nsm", "arbiter=none", "train.steps=60", "train.eval_interval=0",
                 "eval.episodes=1", "train.stop_at=30"), tmp_path)
    path = tmp_path / ckpt.FILENAME
    write_container(path, ckpt.KIND, 1, pickle.dumps({"config": {}}), {"step": 30})
    with pytest.raises(ChainFormatError) as info:
        execute(make_cfg(f"resume={tmp_path}"), tmp_path / "x", [f"resume={tmp_path}"])
    assert str(info.value) == (f"{path}: this {ckpt.KIND} was written by an older ibrl (format version 1, a pickle) "
                               "and cannot be loaded safely; this ibrl reads version 2 (JSON + arrays) only")


@pytest.mark.parametrize("env_id", ["CartPole-v1", "FrozenLake-v1"])
def test_a_plain_data_gymnasium_env_is_restored_exactly_with_its_wrappers(tmp_path, env_id):
    env = gym.make(env_id)
    env.reset(seed=0)
    env.action_space.seed(0)
    for _ in range(5):
        env.step(env.action_space.sample())
    state = through_a_file(ckpt.env_state(env), tmp_path)
    assert state["exact"] and [layer["class"] for layer in state["layers"]][0] == "TimeLimit"
    fresh = gym.make(env_id)
    assert ckpt.restore_env(fresh, state)
    assert fresh.action_space.sample() == env.action_space.sample()  # the action space's generator travelled
    for _ in range(40):
        a = env.action_space.sample()
        assert fresh.action_space.sample() == a
        first, second = env.step(a), fresh.step(a)
        assert same(list(first[:4]), list(second[:4]))
        if first[2] or first[3]:
            break


class _FakeLoop:
    """What the Checkpointer reads of a TrainingLoop: the step, and sync_clock before a periodic write."""

    def __init__(self):
        self.state = type("S", (), {"step": 0})()
        self.agent = self.env = self.arbiter = None
        self.synced = 0

    def sync_clock(self):
        self.synced += 1


@pytest.mark.parametrize("interval, seconds, expected", [
    (0, 10.0, [8, 18, 28, 38]),    # time cadence alone: the first step once 10 s passed since the last write
    (5, 0.0, [5, 10, 15, 20, 25, 30, 35, 40, 45]),  # step cadence alone
    (20, 10.0, [8, 18, 20, 30, 40]),  # both: whichever comes first, each write restarting the clock
    (0, 0.0, []),                  # neither: only at the end
])
def test_checkpoint_cadence_in_steps_and_in_wall_time(monkeypatch, tmp_path, interval, seconds, expected):
    from ibrl.experiment.outputs import Checkpointer

    now = [0.0]
    written = []
    monkeypatch.setattr(ckpt, "save_checkpoint", lambda path, **kw: written.append(kw["state"].step))
    cp = Checkpointer(tmp_path, {}, interval, seconds=seconds, clock=lambda: now[0])
    loop = _FakeLoop()
    cp.on_train_start(loop)
    for step in range(1, 48):  # one second per step, a 3 s step at 5 (a slow evaluation)
        now[0] += 3.0 if step == 5 else 1.0
        loop.state.step = step
        cp.on_step(loop)
    assert written == expected and loop.synced == len(expected)
    cp.enabled = False
    now[0] += 100.0
    cp.on_step(loop)
    assert written == expected  # disabled: never written


def test_the_default_run_checkpoints_on_the_time_cadence_only(tmp_path):
    cfg = make_cfg("env=khepera")
    assert cfg.train.checkpoint_interval == 0 and cfg.train.checkpoint_seconds == 60.0


def test_a_run_with_action_repeat_resumed_mid_episode_equals_the_run_in_one_go(tmp_path):
    """The repeat wrapper holds no state: a checkpoint taken inside an episode continues it exactly."""
    over = ["env=gym", "env.id=Acrobot-v1", "env.action_repeat=4", "arbiter=none", "agent=mfec", "train.steps=400",
            "train.eval_interval=200", "eval.episodes=2", "seed=3"]
    whole = run(make_cfg(*over), tmp_path / "whole")
    assert run(make_cfg(*over, "train.stop_at=210"), tmp_path / "split") is None  # inside the second episode (125-250)
    payload, _ = ckpt.load_checkpoint(tmp_path / "split" / ckpt.FILENAME)
    assert payload["env"]["exact"]
    resumed = execute(make_cfg(f"resume={tmp_path / 'split'}"), tmp_path / "x", [f"resume={tmp_path / 'split'}"])
    assert (tmp_path / "split" / "evaluations.csv").read_text() == (tmp_path / "whole" / "evaluations.csv").read_text()
    assert resumed["eval_return_mean"] == whole["eval_return_mean"] and resumed["train_steps"] == 400
