"""Bad input everywhere (issue #7): every wrong value ends in a clear error naming the problem.

In-process, each case composes the config with the override and runs it; the
error must be one ibrl raises on purpose (an :class:`IbrlError`, possibly
wrapped by Hydra's instantiate) whose message names the key or the problem,
and whose innermost frame is ibrl's own code, not numpy or pymunk.  A few
cases also go through the ``ibrl`` command: non-zero exit, the message on
stderr, and stderr does not end in a numpy/pymunk frame.  A hypothesis test
sets random values on the learning-rate, discount, exploration and K keys:
either the agent is built (and the value was in range) or ConfigError names
the parameter.
"""

from __future__ import annotations

import math
import re
import subprocess
import sys
import traceback
from pathlib import Path

import pytest
from hydra import compose, initialize_config_module
from hydra.core.global_hydra import GlobalHydra
from hydra.core.override_parser.overrides_parser import OverridesParser
from hypothesis import HealthCheck, given, settings, strategies as st
from omegaconf import OmegaConf
from omegaconf.errors import ValidationError

from ibrl.core.errors import ConfigError, IbrlError
from ibrl.experiment.app import register
from ibrl.experiment.build import build_agent, build_env
from ibrl.experiment.run import run
from tests.helpers import TINY_POMDP

IBRL = str(Path(sys.executable).parent / "ibrl")
QUICK = ["train.progress=false", "train.log_interval=0", "output.plots=false", "train.steps=20",
         "train.eval_interval=0", "eval.episodes=1", "eval.max_steps=5"]

GOOD_POMDP = TINY_POMDP


def compose_cfg(*overrides):
    register()
    GlobalHydra.instance().clear()
    with initialize_config_module("ibrl.conf", version_base="1.3"):
        return compose("config", overrides=[*QUICK, *overrides])


_BASES: dict = {}


def config_with(*overrides):
    """``compose_cfg(*overrides)``, faster: group choices are composed once (Hydra takes ~0.7 s a
    composition), then the ``key=value`` overrides are applied as Hydra applies them (parsed by its
    override grammar, merged into the typed config)."""
    groups = tuple(o for o in overrides if "." not in o.split("=", 1)[0])
    if groups not in _BASES:
        _BASES[groups] = compose_cfg(*groups)
    cfg = _BASES[groups].copy()
    for o in OverridesParser.create().parse_overrides([o for o in overrides if o.split("=", 1)[0] not in
                                                       [g.split("=", 1)[0] for g in groups]]):
        OmegaConf.update(cfg, o.key_or_group, o.value(), merge=True)
    return cfg


def root_cause(exc: BaseException) -> BaseException:
    while exc.__cause__ is not None or (exc.__context__ is not None and not exc.__suppress_context__):
        exc = exc.__cause__ or exc.__context__
    return exc


def assert_clear_error(exc: BaseException, pattern: str) -> None:
    """``exc`` (or what it wraps) is an IbrlError matching ``pattern``, raised from ibrl's own code."""
    cause = root_cause(exc)
    assert isinstance(cause, IbrlError), f"{type(cause).__name__}: {cause}"
    assert re.search(pattern, str(cause)), f"{pattern!r} not in {cause}"
    frames = traceback.extract_tb(cause.__traceback__)
    if frames:
        last = frames[-1].filename
        assert "/ibrl/" in last.replace("\\", "/") and not re.search(r"numpy|pymunk", last), last


def malformed_pomdp(tmp_path: Path) -> Path:
    path = tmp_path / "bad.POMDP"
    path.write_text(GOOD_POMDP.replace("T: open uniform", "T: open : left : right foo"))
    return path


# (overrides, message pattern): one per guarantee of issue #7, plus the run settings
CASES = [
    (["agent.selector.k=-1"], r"selector: k must be an integer >= 1, got -1"),
    (["agent.selector.k=0"], r"k must be an integer >= 1, got 0"),
    (["agent=window_q", "agent.k=-1"], r"window_q: k must be an integer >= 0, got -1"),
    (["update.alpha=0"], r"alpha must be in \(0, 1\], got 0"),
    (["update.alpha=1.5"], r"alpha must be in \(0, 1\], got 1.5"),
    (["update.alpha=-0.2"], r"alpha must be in \(0, 1\]"),
    (["agent=tabular_q", "agent.alpha=0"], r"alpha must be in \(0, 1\]"),
    (["agent=nsm", "update.beta=1.01"], r"beta must be in \(0, 1\]"),
    (["update.gamma=-0.1"], r"gamma must be in \[0, 1\], got -0.1"),
    (["update.gamma=1.5"], r"gamma must be in \[0, 1\], got 1.5"),
    (["agent=tabular_q", "agent.gamma=2"], r"gamma must be in \[0, 1\]"),
    (["policy.epsilon=-0.1"], r"epsilon must be in \[0, 1\], got -0.1"),
    (["policy.epsilon=1.5"], r"epsilon must be in \[0, 1\], got 1.5"),
    (["agent=window_q", "agent.epsilon=7"], r"epsilon must be in \[0, 1\]"),
    (["policy=softmax", "policy.temperature=0"], r"temperature must be a positive number"),
    (["agent.capacity=1"], r"capacity must be >= 2 or None, got 1"),
    (["metric.base_weight=-1"], r"base_weight must be a finite number >= 0"),
    (["agent=instance", "metric=rbf", "metric.bandwidth=0"], r"bandwidth must be a positive number"),
    (["agent.selector.pool=nearest"], r"pool must be 'global' or 'per_action'"),
    (["update.weights=mean"], r"weights must be 'max', 'sum' or 'raw'"),
    (["seed=-1"], r"seed must be an integer >= 0, got -1"),
    (["train.steps=-5"], r"train.steps must be an integer >= 0, got -5"),
    (["train.checkpoint_interval=-1"], r"train.checkpoint_interval must be an integer >= 0"),
    (["train.checkpoint_seconds=-1"], r"train.checkpoint_seconds must be a number of seconds >= 0"),
    (["train.checkpoint_seconds=nan"], r"train.checkpoint_seconds must be a number of seconds >= 0"),
    (["train.eval_interval=-3"], r"train.eval_interval must be an integer >= 0"),
    (["eval.episodes=0"], r"eval.episodes must be an integer >= 1, got 0"),
    (["eval.max_steps=0"], r"eval.max_steps must be an integer >= 1 or null, got 0"),
    (["env.max_episode_steps=0"], r"max_episode_steps must be >= 1, got 0"),
    (["env.sensor_noise=-1"], r"sensor_noise must be a finite number >= 0"),
    (["env.light_cuts=[0.5,0.25,0.1]"], r"light_cuts must be three increasing numbers"),
    # the Khepera room (env.layout.* is the RoomLayout, null keeps env.room's value)
    (["env.layout.width=0", "env.layout.height=0"], r"room is empty or degenerate"),
    (["env.layout.width=40"], r"room is empty or degenerate: 40.0 x 600.0 mm"),
    (["env.layout.light=[450,300]"], r"light \(450.0, 300.0\) is inside obstacle boxes\[0\]"),
    (["env.layout.light=[2000,300]"], r"light \(2000.0, 300.0\) is outside the room"),
    (["env.layout.starts=[[450,300,0]]"], r"starts\[0\] = \(450.0, 300.0, 0\): robot at .* overlaps obstacle boxes\[0\]"),
    (["env.layout.starts=[[10,10,0]]"], r"starts\[0\] .* is not inside the room"),
    (["env.layout.starts=[[80,80,7]]"], r"starts\[0\]: orientation must be a compass index 0..3"),
    (["env.layout.starts=[]"], r"starts is empty"),
    (["env.layout.boxes=[[1,2,3]]"], r"boxes\[0\] must have 4 numbers"),
    (["env.layout.boxes=[[500,100,400,200]]"], r"boxes\[0\] .* is degenerate"),
    # .POMDP files
    (["env=pomdp_file", "env.path=/nonexistent/problem.POMDP", "arbiter=none", "agent=nsm"],
     r"/nonexistent/problem.POMDP: no such file"),
    (["env=pomdp_file", "env.path=.", "arbiter=none", "agent=nsm"], r"cannot read the file"),
    (["env=pomdp_file", "env.path={bad}", "arbiter=none", "agent=nsm"],
     r"bad.POMDP:8: expected a probability after 'T: open : left : right', got 'foo'"),
]


@pytest.mark.parametrize("overrides, pattern", CASES, ids=[" ".join(c[0]) for c in CASES])
def test_bad_value_is_refused_naming_the_problem(tmp_path, overrides, pattern):
    overrides = [o.replace("{bad}", str(malformed_pomdp(tmp_path))) for o in overrides]
    cfg = config_with(*overrides)
    with pytest.raises(Exception) as info:
        run(cfg, tmp_path / "out")
    assert_clear_error(info.value, pattern)
    assert not (tmp_path / "out" / "metrics.json").exists()  # never a silently wrong run


def test_wrong_types_fail_at_composition_naming_the_key():
    from hydra.errors import ConfigCompositionException

    for override, key in [("agent.selector.k=many", "k"), ("env.layout.light=bright", "light"), ("seed=1.5", "seed")]:
        with pytest.raises(ConfigCompositionException) as info:
            compose_cfg(override)
        text = f"{info.value} {info.value.__cause__}"
        assert override.split("=")[0] in text and key in text, text


def _ibrl(args, cwd):
    return subprocess.Popen([IBRL, *args], cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def test_command_line_errors_exit_non_zero_with_the_message(tmp_path):
    """Through the ``ibrl`` command (run concurrently: each start costs ~2 s)."""
    bad = malformed_pomdp(tmp_path)
    cli = {
        "k": (["agent.selector.k=-1"], "selector: k must be an integer >= 1, got -1"),
        "light": (["env.layout.light=[450,300]"], "is inside obstacle boxes[0]"),
        "malformed": (["env=pomdp_file", f"env.path={bad}", "agent=nsm", "arbiter=none"],
                      "bad.POMDP:8: expected a probability after 'T: open : left : right', got 'foo'"),
        "seed": (["seed=-3"], "seed must be an integer >= 0, got -3"),
    }
    procs = {}
    for name, (args, _) in cli.items():
        (tmp_path / name).mkdir()
        procs[name] = _ibrl([*QUICK, *args], tmp_path / name)
    for name, proc in procs.items():
        _, err = proc.communicate(timeout=180)
        assert proc.returncode != 0, name
        assert cli[name][1] in err, (name, err)
        frames = re.findall(r'File "([^"]+)"', err)
        assert not (frames and re.search(r"numpy|pymunk", frames[-1])), (name, frames[-1])
        assert not list((tmp_path / name).rglob("metrics.json")), name


# ------------------------------------------------------------------ fuzzed values
PARAMS = {
    # key: (constructor parameter named in the message, valid range check)
    "update.alpha": ("alpha", lambda v: 0 < v <= 1),
    "update.gamma": ("gamma", lambda v: 0 <= v <= 1),
    "policy.epsilon": ("epsilon", lambda v: 0 <= v <= 1),
    "agent.selector.k": ("k", lambda v: v >= 1),
}

values = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-(2**40), 2**40),
                   st.sampled_from([0, 1, 0.0, 1.0, -0.0, 1e-300, 1 + 1e-12, True, False]))


@pytest.fixture(scope="module")
def tiger_cfg():
    return config_with("env=tiger", "arbiter=none")


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(key=st.sampled_from(sorted(PARAMS)), value=values)
def test_fuzz_learning_parameters(tiger_cfg, key, value):
    cfg = tiger_cfg.copy()
    name, valid = PARAMS[key]
    try:
        OmegaConf.update(cfg, key, value, merge=True)
    except ValidationError as exc:  # the schema's type check (e.g. 2.5 for the integer k)
        assert key.rsplit(".", 1)[1] in str(exc)
        return
    set_value = OmegaConf.select(cfg, key)
    env = build_env(cfg.env)
    try:
        agent = build_agent(cfg.agent, env, 0)
    except Exception as exc:
        cause = root_cause(exc)
        assert isinstance(cause, ConfigError), f"{type(cause).__name__}: {cause}"
        assert name in str(cause)
        assert isinstance(set_value, bool) or not (math.isfinite(float(set_value)) and valid(set_value)), cause
        return
    assert not isinstance(set_value, bool) and math.isfinite(float(set_value)) and valid(set_value), \
        f"{key}={set_value!r} was accepted"
    obs, info = env.reset(seed=0)
    agent.step(*env.step(agent.begin_episode(obs, info))[:4])
