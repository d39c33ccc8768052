"""Determinism (issue #7): the same config and seed give bit-identical runs.

Bit-identical means: the agent's chain (actions, features, rewards, episode
ids, terminal flags) and its Q values compared as raw bytes, the policy's
and the env's RNG states, the arbiter's counters, ``episodes.csv``,
``evaluations.csv``, ``config.yaml`` and ``metrics.json`` (timing keys aside)
all equal.  Within a process (two runs), across processes (two ``ibrl``
commands with different ``PYTHONHASHSEED``, and against the in-process
run), and across the joblib launcher (a 2-job sweep against the same
configs run singly).  The Khepera run exercises the pymunk physics and the
reflex arbiter; McCallum's maze the NSM agent on a ``.POMDP`` problem.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from hydra import compose, initialize_config_module
from hydra.core.global_hydra import GlobalHydra
from omegaconf import OmegaConf

from ibrl.experiment import checkpoint as ckpt
from ibrl.experiment.run import run
from ibrl.experiment.training import TIMING_KEYS

IBRL = str(Path(sys.executable).parent / "ibrl")
QUIET = ["train.progress=false", "train.log_interval=0", "output.plots=false"]
KHEPERA = ["env=khepera", "agent=wnnm", "arbiter=reflex", "env.max_episode_steps=120", "train.steps=300",
           "train.eval_interval=150", "train.checkpoint_interval=100", "eval.max_steps=15", "policy.epsilon=0.2"]
MAZE = ["env=mccallum_maze", "agent=nsm", "arbiter=none", "train.steps=400", "train.eval_interval=200",
        "train.checkpoint_interval=200", "eval.episodes=3"]


def make_cfg(*overrides):
    GlobalHydra.instance().clear()
    with initialize_config_module("ibrl.conf", version_base="1.3"):
        return compose("config", overrides=[*QUIET, *overrides])


def snapshot(run_dir: Path) -> dict:
    """Everything a run leaves that must be reproducible, as comparable (bytes-level) values."""
    payload, meta = ckpt.load_checkpoint(run_dir / ckpt.FILENAME)
    agent, env, state = payload["agent"], payload["env"], payload["state"]
    snap = {
        "metrics": {k: v for k, v in json.loads((run_dir / "metrics.json").read_text()).items()
                    if k not in TIMING_KEYS},
        "episodes.csv": (run_dir / "episodes.csv").read_text(),
        "evaluations.csv": (run_dir / "evaluations.csv").read_text(),
        "config.yaml": (run_dir / "config.yaml").read_text(),
        "meta": {k: v for k, v in meta.items()},
        "episode_rows": state.episode_rows,
        "eval_rows": state.eval_rows,
        "counters": (state.step, state.episode, state.counts),
        "arbiter": dict(payload["arbiter"].activations),
        "env_rng": env["layers"][-1]["state"]["np_random"].bit_generator.state,
    }
    chain = getattr(agent, "chain", None)
    if chain is not None:
        for name in ("actions", "features", "rewards", "episodes", "terminals", "q"):
            arr = getattr(chain, name)()
            snap[f"chain.{name}"] = (arr.dtype.str, arr.shape, arr.tobytes())
        snap["chain.span"] = (chain.start, chain.end, chain.n_episodes)
    if hasattr(agent, "policy") and hasattr(agent.policy, "get_state"):
        snap["policy"] = repr(agent.policy.get_state())
    return snap


def assert_same(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    for key in a:
        assert a[key] == b[key], f"{key} differs"


@pytest.fixture(scope="module")
def khepera_reference(tmp_path_factory):
    out = tmp_path_factory.mktemp("khepera-ref")
    run(make_cfg(*KHEPERA), out)
    return snapshot(out)


def test_two_khepera_runs_in_one_process_are_bit_identical(tmp_path, khepera_reference):
    run(make_cfg(*KHEPERA), tmp_path)
    again = snapshot(tmp_path)
    assert_same(again, khepera_reference)
    assert len(again["chain.q"][2]) > 0 and again["counters"][0] == 300


def test_two_maze_runs_in_one_process_are_bit_identical(tmp_path):
    run(make_cfg(*MAZE), tmp_path / "a")
    run(make_cfg(*MAZE), tmp_path / "b")
    assert_same(snapshot(tmp_path / "a"), snapshot(tmp_path / "b"))


def test_a_different_seed_gives_a_different_run(tmp_path, khepera_reference):
    """The comparison can fail: seed 1 differs from seed 0 (so the equalities above are not vacuous)."""
    run(make_cfg(*KHEPERA, "seed=1"), tmp_path)
    other = snapshot(tmp_path)
    assert other["chain.actions"] != khepera_reference["chain.actions"]
    assert other["env_rng"] != khepera_reference["env_rng"]


def _spawn(args, cwd: Path, hash_seed: str) -> subprocess.Popen:
    cwd.mkdir(parents=True, exist_ok=True)
    env = {**os.environ, "PYTHONHASHSEED": hash_seed}
    return subprocess.Popen([IBRL, *args], cwd=cwd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)


def _wait(proc: subprocess.Popen) -> None:
    out, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, f"{proc.args} exited {proc.returncode}\n{out}\n{err}"


@pytest.mark.slow
def test_two_processes_are_bit_identical_and_equal_the_in_process_run(tmp_path, khepera_reference):
    procs = [_spawn([*QUIET, *KHEPERA, f"hydra.run.dir={tmp_path / name / 'out'}"], tmp_path / name, seed)
             for name, seed in (("one", "1"), ("two", "12345"))]
    for proc in procs:
        _wait(proc)
    one, two = snapshot(tmp_path / "one" / "out"), snapshot(tmp_path / "two" / "out")
    assert_same(one, two)
    assert_same(one, khepera_reference)


@pytest.mark.slow
def test_joblib_sweep_equals_the_same_configs_run_singly(tmp_path):
    sweep = ["-m", "hydra/launcher=joblib", "hydra.launcher.n_jobs=2", f"hydra.sweep.dir={tmp_path / 'sweep'}",
             "seed=0,1"]
    _wait(_spawn([*sweep, *QUIET, *MAZE], tmp_path, "7"))
    jobs = sorted((tmp_path / "sweep").glob("*/metrics.json"))
    assert len(jobs) == 2
    by_seed = {}
    for job in jobs:
        by_seed[int(OmegaConf.load(job.parent / "config.yaml").seed)] = snapshot(job.parent)
    assert set(by_seed) == {0, 1}
    for seed in (0, 1):
        run(make_cfg(*MAZE, f"seed={seed}"), tmp_path / f"single{seed}")
        assert_same(by_seed[seed], snapshot(tmp_path / f"single{seed}"))
    assert by_seed[0]["chain.actions"] != by_seed[1]["chain.actions"]


@pytest.mark.slow
def test_checkpoints_on_the_time_cadence_change_nothing_and_resume_exactly(tmp_path):
    """A checkpoint at every step (train.checkpoint_seconds below any step's time), stopped and resumed midway,
    leaves the run bit-identical to one that never checkpoints before the end."""
    from ibrl.experiment.app import execute

    never = [*MAZE, "train.steps=240", "train.eval_interval=120", "train.checkpoint_interval=0",
             "train.checkpoint_seconds=0"]
    every = [*never[:-1], "train.checkpoint_seconds=1e-9"]
    run(make_cfg(*never), tmp_path / "never")
    assert run(make_cfg(*every, "train.stop_at=150"), tmp_path / "every") is None
    execute(make_cfg(f"resume={tmp_path / 'every'}"), tmp_path / "x", [f"resume={tmp_path / 'every'}"])
    one, two = snapshot(tmp_path / "never"), snapshot(tmp_path / "every")
    assert "checkpoint_seconds: 1.0e-09" in two.pop("config.yaml") and one.pop("config.yaml")
    assert_same(one, two)
