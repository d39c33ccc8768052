"""benchmarks/deep_baseline.py: POPGym's normalised return, atomic resumable rows, a tiny RecurrentPPO run.

The script needs the optional ``deep`` extra (sb3-contrib, torch) that CI
does not install: the tests that train skip without it, those of the
evaluation and the CSV need popgym only (or nothing).
"""

from __future__ import annotations

import csv
import importlib.util
import os
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def deep():
    spec = importlib.util.spec_from_file_location("deep_baseline", ROOT / "benchmarks" / "deep_baseline.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_evaluation_seeds_are_ibrls(deep):
    """The baseline's evaluation episodes are those of ibrl's own runs of the same seed."""
    from ibrl.experiment.evaluation import EvalSettings

    for seed in (0, 1, 7):
        assert EvalSettings().first_seed(seed) == deep.EVAL_SEED_OFFSET + seed * deep.EVAL_SEED_STRIDE


class RepeatFirstOracle:
    """Answers the first card of the episode: POPGym's best play on RepeatFirst (return exactly 1.0).

    The observation is one-hot ``(card: 4, previous action: 4, first step: 2)``;
    the first card is read when ``episode_start`` is set and carried in the
    recurrent state, as an LSTM policy's would be.
    """

    def __init__(self):
        self.starts = 0

    def predict(self, obs, state=None, episode_start=None, deterministic=False):
        assert deterministic and obs.shape == (1, 10)
        if episode_start[0]:
            self.starts += 1
            assert obs[0, 8:].tolist() == [0, 1]  # the first-step flag
            state = int(np.argmax(obs[0, :4]))
        return np.array([state]), state


class AlwaysZero:
    def predict(self, obs, state=None, episode_start=None, deterministic=False):
        return np.array([0]), None


def test_evaluation_is_popgyms_normalised_return(deep):
    pytest.importorskip("popgym")
    oracle = RepeatFirstOracle()
    returns = deep.evaluate(oracle, "RepeatFirstEasy", seed=0, episodes=5)
    assert oracle.starts == 5
    np.testing.assert_allclose(returns, 1.0)  # POPGym scales the best episode to 1.0
    # a fixed answer is right on every card when the first card has its suit (1.0), else wrong on all (-1.0)
    zero = deep.evaluate(AlwaysZero(), "RepeatFirstEasy", seed=0, episodes=20)
    assert -0.8 < zero.mean() < -0.2
    assert set(np.round(zero, 6)) == {-1.0, 1.0}  # and the episodes reset with different seeds


@pytest.mark.parametrize("task", ["RepeatPreviousEasy", "BattleshipEasy", "AutoencodeEasy"])
def test_ibrl_adapter_and_popgym_fallback_give_the_same_env(deep, task):
    pytest.importorskip("popgym")
    pytest.importorskip("ibrl.envs.popgym")
    envs = [deep.make_task_env(task, adapter) for adapter in ("ibrl", "popgym")]
    assert envs[0].observation_space == envs[1].observation_space
    assert envs[0].action_space == envs[1].action_space  # Battleship's 8 x 8 board: Discrete(64) in both
    actions = np.random.default_rng(0).integers(envs[0].action_space.n, size=300)
    streams = []
    for env in envs:
        obs, _ = env.reset(seed=7)
        stream = [obs]
        for a in actions:
            obs, reward, terminated, truncated, _ = env.step(int(a))
            stream.append(np.append(obs, reward))
            if terminated or truncated:
                break
        streams.append(np.concatenate(stream))
    np.testing.assert_array_equal(streams[0], streams[1])


class DrawsGlobally:
    """A policy that draws from numpy's global generator (as popgym's Deck does when given no generator)."""

    def predict(self, obs, state=None, episode_start=None, deterministic=False):
        return np.array([np.random.randint(4)]), None


def test_evaluation_leaves_the_global_random_state_alone(deep):
    # sb3 draws its minibatches from numpy's global generator: evaluating between budgets must not move it
    pytest.importorskip("popgym")
    np.random.seed(123)
    expected = np.random.random(3)
    np.random.seed(123)
    deep.evaluate(DrawsGlobally(), "RepeatFirstEasy", seed=0, episodes=2)
    np.testing.assert_array_equal(np.random.random(3), expected)


def _row(deep, **over):
    row = {c: "" for c in deep.COLUMNS}
    row.update(task="RepeatFirstEasy", seed=0, budget=10, normalised_return_mean="0.5", eval_episodes=3,
               settings=deep.SETTINGS)
    row.update(over)
    return row


def test_rows_append_atomically_and_are_skipped_when_done(deep, tmp_path, monkeypatch):
    path = tmp_path / "out" / "rows.csv"
    deep.append_row(path, _row(deep, seed=0))
    deep.append_row(path, _row(deep, seed=1, normalised_return_mean="0.7"))
    rows = deep.read_rows(path)
    assert [r["seed"] for r in rows] == ["0", "1"]
    if os.name == "posix":  # a plain file's mode, not mkstemp's private 0600
        umask = os.umask(0)
        os.umask(umask)
        assert path.stat().st_mode & 0o777 == 0o666 & ~umask
    assert deep.done_keys(rows, eval_episodes=3) == {("RepeatFirstEasy", 0, 10), ("RepeatFirstEasy", 1, 10)}
    assert deep.done_keys(rows, eval_episodes=100) == set()  # another evaluation is not the same row

    before = path.read_bytes()

    def broken_replace(src, dst):
        raise OSError("disk gone")

    monkeypatch.setattr(deep.os, "replace", broken_replace)
    with pytest.raises(OSError):
        deep.append_row(path, _row(deep, seed=2))
    assert path.read_bytes() == before  # the old file is whole
    assert not list(path.parent.glob("*.tmp"))  # no temporary left behind

    table = deep.table(rows)
    assert "0.600 ± 1.271" in table and "0,1" in table  # t(0.975, 1) * 0.1414 / sqrt(2)


def _append_many(script: str, path: str, seeds: range) -> None:
    spec = importlib.util.spec_from_file_location("deep_baseline", script)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    for seed in seeds:
        module.append_row(Path(path), _row(module, seed=seed))


def test_shards_appending_at_once_lose_no_row(tmp_path):
    pytest.importorskip("fcntl")
    import multiprocessing

    path = tmp_path / "rows.csv"
    script = str(ROOT / "benchmarks" / "deep_baseline.py")
    ctx = multiprocessing.get_context("spawn")
    procs = [ctx.Process(target=_append_many, args=(script, str(path), range(k * 25, (k + 1) * 25)))
             for k in range(2)]
    for p in procs:
        p.start()
    for p in procs:
        p.join(60)
        assert p.exitcode == 0
    seeds = sorted(int(r["seed"]) for r in csv.DictReader(path.open(newline="")))
    assert seeds == list(range(50))


@pytest.mark.slow
def test_tiny_run_writes_rows_then_resumes_without_training(deep, tmp_path, monkeypatch, capsys):
    pytest.importorskip("sb3_contrib", reason="the deep extra (sb3-contrib, torch) is not installed")
    pytest.importorskip("popgym")
    path = tmp_path / "deep.csv"
    args = ["--tasks", "RepeatFirstEasy", "--budgets", "64", "128", "--seeds", "0", "--eval-episodes", "2",
            "--csv", str(path)]
    assert deep.main(args) == 0
    with path.open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert [(r["budget"], r["env_steps"]) for r in rows] == [("64", "128"), ("128", "128")]  # whole rollouts of 128
    for r in rows:
        assert -1.0 <= float(r["normalised_return_mean"]) <= 1.0
        assert r["settings"] == deep.SETTINGS and r["sb3_contrib"].startswith("2.9")

    import sb3_contrib

    def no_training(*a, **k):
        raise AssertionError("a row already in the CSV was trained again")

    monkeypatch.setattr(sb3_contrib, "RecurrentPPO", no_training)
    before = path.read_bytes()
    assert deep.main(args) == 0
    assert path.read_bytes() == before
    assert "RepeatFirstEasy" in capsys.readouterr().out


@pytest.fixture
def recorded_models(monkeypatch):
    """``(keyword arguments, model)`` of every RecurrentPPO the script builds (skips without the deep extra)."""
    pytest.importorskip("sb3_contrib", reason="the deep extra (sb3-contrib, torch) is not installed")
    pytest.importorskip("popgym")
    import sb3_contrib

    made = []
    real = sb3_contrib.RecurrentPPO

    def recording(*a, **k):
        model = real(*a, **k)
        made.append((k, model))
        return model

    monkeypatch.setattr(sb3_contrib, "RecurrentPPO", recording)
    return made


@pytest.mark.slow
def test_small_settings_run_sixteen_envs_and_are_their_own_rows(deep, tmp_path, recorded_models):
    path = tmp_path / "deep.csv"
    deep.append_row(path, _row(deep, budget=64, eval_episodes=2))  # a defaults row: not the small one
    args = ["--tasks", "RepeatFirstEasy", "--budgets", "64", "--seeds", "0", "--eval-episodes", "2",
            "--csv", str(path), "--settings", "small"]
    assert deep.main(args) == 0
    rows = deep.read_rows(path)
    assert [(r["settings"], r["env_steps"]) for r in rows] == [(deep.SETTINGS, ""), ("small", "2048")]  # 16 x 128
    (kwargs, model), = recorded_models
    assert model.n_envs == 16
    assert kwargs["n_epochs"] == 2 and kwargs["policy_kwargs"]["lstm_hidden_size"] == 64
    assert deep.done_keys(rows, 2, "small") == {("RepeatFirstEasy", 0, 64)}
    assert "small" in deep.table(rows) and deep.SETTINGS in deep.table(rows)
    with pytest.raises(SystemExit):
        deep.main(args[:-1] + ["tiny"])  # an unknown profile is refused by argparse


def test_whole_sequence_lstm_is_sb3_contribs_per_step_loop(deep):
    """The one-call LSTM gives sb3-contrib's outputs, states and gradients on update-shaped sequences."""
    torch = pytest.importorskip("torch", reason="the deep extra (sb3-contrib, torch) is not installed")
    pytest.importorskip("sb3_contrib", reason="the deep extra (sb3-contrib, torch) is not installed")
    from sb3_contrib.common.recurrent.policies import RecurrentActorCriticPolicy

    fast = deep.whole_sequence_policy()._process_sequence
    slow = RecurrentActorCriticPolicy._process_sequence
    torch.manual_seed(0)
    lstm = torch.nn.LSTM(5, 7, num_layers=2)
    n_seq, length = 6, 9
    # as an update's minibatch: an episode starts only at a sequence's first step, or nowhere (a rollout's
    # first sequence continues an episode from its stored state)
    starts = torch.zeros(n_seq, length)
    starts[[0, 2, 3], 0] = 1.0
    results = []
    for process in (fast, slow):
        features = torch.randn(n_seq * length, 5, generator=torch.Generator().manual_seed(1), requires_grad=True)
        states = tuple(torch.randn(2, n_seq, 7, generator=torch.Generator().manual_seed(s)) for s in (2, 3))
        lstm.zero_grad()
        out, (h, c) = process(features, states, starts.reshape(-1), lstm)
        (out.square().sum() + h.sum() + c.sum()).backward()
        results.append((out.detach(), h.detach(), c.detach(), features.grad, lstm.weight_hh_l0.grad.clone()))
    for a, b in zip(*results):
        torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-6)
    # a start after a sequence's first step (never in sb3-contrib's updates) takes sb3-contrib's own loop
    starts[1, 4] = 1.0
    features = torch.randn(n_seq * length, 5)
    states = (torch.zeros(2, n_seq, 7), torch.zeros(2, n_seq, 7))
    torch.testing.assert_close(fast(features, states, starts.reshape(-1), lstm)[0],
                               slow(features, states, starts.reshape(-1), lstm)[0])


@pytest.mark.slow
def test_trained_settings_run_the_whole_sequence_policy(deep, tmp_path, recorded_models):
    path = tmp_path / "deep.csv"
    args = ["--tasks", "RepeatFirstEasy", "--budgets", "64", "--seeds", "0", "--eval-episodes", "2",
            "--csv", str(path), "--settings", "trained"]
    assert deep.main(args) == 0
    ((_, model),) = recorded_models
    hyper = deep.TRAINED
    assert type(model.policy).__name__ == "WholeSequenceLstmPolicy"
    assert (model.n_envs, model.n_steps, model.batch_size, model.n_epochs) == (
        hyper["n_envs"], hyper["n_steps"], hyper["batch_size"], hyper["n_epochs"])
    rows = deep.read_rows(path)
    assert [(r["settings"], int(r["env_steps"])) for r in rows] == [("trained", hyper["n_envs"] * hyper["n_steps"])]


def test_profile_selection_judges_candidates_on_the_rows_all_of_them_ran():
    spec = importlib.util.spec_from_file_location("select_deep", ROOT / "docs" / "results" / "popgym" / "select_deep.py")
    select = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(select)
    last = str(select.BUDGETS[-1])

    def row(name, task, seed, value, budget=last):
        return {"settings": name, "task": task, "seed": str(seed), "budget": budget, "normalised_return_mean": str(value)}

    rows = [row("select-a", "T", 100, 0.0), row("select-a", "T", 101, 0.2), row("select-a", "T", 102, 1.0),
            row("select-b", "T", 100, 0.1), row("select-b", "T", 101, 0.3),  # b did not run seed 102
            row("select-b", "T", 102, 9.0, budget="10000"), row("small", "T", 102, 9.0)]
    means = select.pick(rows, ["select-a", "select-b"])
    assert means == {"select-a": (pytest.approx(0.1), 2), "select-b": (pytest.approx(0.2), 2)}
    assert min(select.SEEDS) >= 100
    with pytest.raises(SystemExit):
        select.main(["--seeds", "3", "--table-only"])  # a reported seed never chooses settings
