"""Run checkpoints (ibrl.experiment.checkpoint): contents, integrity, envs that cannot be stored exactly."""

from __future__ import annotations

import threading

import gymnasium as gym
import numpy as np
import pytest
from hydra import compose, initialize_config_module
from hydra.core.global_hydra import GlobalHydra

from ibrl.core.errors import ChainFormatError
from ibrl.experiment import checkpoint as ckpt
from ibrl.experiment.app import execute
from ibrl.experiment.loop import TIMING_KEYS, run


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
