"""ibrl.core.sums: float sums that are the same on every Python version ibrl supports."""

from __future__ import annotations

import builtins
import functools
import operator
import sys

import pytest

from hypothesis import given
from hypothesis import strategies as st

from ibrl.core.evaluation import EvalEpisode
from ibrl.core.sums import sequential_sum

floats = st.floats(allow_nan=False, allow_infinity=False, min_value=-1e12, max_value=1e12)


def test_the_sum_is_left_to_right_with_one_rounding_per_addition_on_every_version():
    # Python 3.12's compensated sum() gives 1.0 here; 3.11's, and this, 0.9999999999999999.
    assert sequential_sum([0.1] * 10) == 0.9999999999999999
    assert sequential_sum([1e16, 1.0, -1e16]) == 0.0  # compensated: 1.0
    assert sequential_sum([]) == 0.0 and sequential_sum(iter([2.5, 0.5])) == 3.0


@given(st.lists(floats, max_size=40))
def test_the_sum_is_a_running_total(values):
    assert sequential_sum(values) == functools.reduce(operator.add, values, 0.0)


def test_an_episodes_return_is_the_running_total_a_loop_keeps():
    rewards = [0.1] * 10 + [-0.7, 0.3]
    total = 0.0
    for r in rewards:
        total += r
    assert EvalEpisode(actions=[0] * len(rewards), rewards=rewards).ret == total


# ------------------------------------------------------------ no float goes through the built-in sum
RUNS = [
    ["env=khepera", "env.max_episode_steps=60", "agent=wnnm_novelty_replay"],  # reflex arbiter, novelty, replay
    ["env=khepera_continuous", "env.max_episode_steps=60", "agent=kernel"],
    ["env=mccallum_maze", "agent=usm"],
    ["env=mccallum_maze", "agent=nsm", "policy=softmax"],
    ["env=gym", "env.id=CartPole-v1", "arbiter=none", "agent=mfec"],
    ["env=gym", "env.id=CartPole-v1", "arbiter=none", "agent=window_kernel"],
]


@pytest.mark.parametrize("overrides", RUNS, ids=lambda o: " ".join(o))
def test_no_float_sum_of_a_run_goes_through_the_builtin_sum(overrides, tmp_path, monkeypatch):
    """The built-in ``sum`` rounds floats differently from Python 3.12 on: ibrl's code must not hand it one.

    A run (training, evaluation, figures, diagnostics, the progress line and
    the logs) is made with ``builtins.sum`` replaced by one that fails when a
    call from ibrl's own code passes a float, so a new ``sum(rewards)`` fails
    here on every Python, not only on those where the result would change.
    """
    from hydra import compose, initialize_config_module
    from hydra.core.global_hydra import GlobalHydra

    from ibrl.experiment.run import run

    real_sum = builtins.sum

    def checked_sum(iterable, /, start=0):
        values = list(iterable)
        caller = sys._getframe(1).f_globals.get("__name__", "")
        if caller.split(".")[0] == "ibrl" and any(isinstance(v, float) for v in [start, *values]):
            raise AssertionError(f"{caller} adds floats with the built-in sum (use ibrl.core.sums.sequential_sum)")
        return real_sum(values, start)

    GlobalHydra.instance().clear()
    with initialize_config_module("ibrl.conf", version_base="1.3"):
        cfg = compose("config", overrides=["train.progress=false", "output.plots=false", "train.steps=300",
                                           "train.eval_interval=150", "eval.episodes=2", "eval.max_steps=40",
                                           "seed=1", *overrides])
    monkeypatch.setattr(builtins, "sum", checked_sum)
    metrics = run(cfg, tmp_path)
    assert metrics["train_steps"] == 300
