"""The recurrent deep baseline on POPGym: sb3-contrib's RecurrentPPO (LSTM) at ibrl's budgets and seeds.

    python benchmarks/deep_baseline.py [--tasks RepeatFirstEasy RepeatPreviousEasy ... | easy]
        [--budgets 10000 100000] [--seeds 0 1 ... 9] [--eval-episodes 100] [--settings sb3c-defaults | small | trained]
        [--csv docs/results/popgym/deep_baseline.csv] [--shard K/N] [--table-only] [--markdown]

Needs the ``deep`` extra (``pip install torch==2.13.0`` first where a CPU
wheel is wanted, then ``pip install -e '.[deep,benchmarks]'``).

For every task and seed, one RecurrentPPO run (``MlpLstmPolicy``; with
``--settings sb3c-defaults``, the default, sb3-contrib's defaults,
:data:`HYPERPARAMETERS`; with ``--settings small``, 16 envs per rollout, 2
epochs and a 64-unit LSTM, :data:`SMALL`, about 30 times cheaper per env
step; with ``--settings trained``, :data:`TRAINED`, 8 times ``small``'s
gradient steps per env step at about its cost, the LSTM run over whole
training sequences) trains up to the largest budget; at each budget on the way (learning continues from where it
stopped, so the 10^4 row is the first 10^4 steps of the 10^5 run) the
policy plays ``--eval-episodes`` greedy episodes (``deterministic=True``, the
LSTM state carried through the episode) on a fresh env, episode ``k`` reset
with seed ``1_000_000 + 10_000 * seed + k``, the episodes of ibrl's own
evaluation of that seed (a test holds the two schemes equal).  The figure is
POPGym's normalised return: POPGym scales each task's rewards so that the
undiscounted episode return is at most 1.0, so it is the mean episode
return.

The observation is POPGym's baseline convention (its ``baselines/ppo.py``):
the task's observation, the previous action (``PreviousAction``) and a
first-step flag (``Antialias``), one-hot encoded (gymnasium's
``FlattenObservation``).  ``MultiDiscrete`` actions (Battleship,
MineSweeper) are flattened to ``Discrete``.  The env comes from ibrl's
POPGym adapter (``ibrl.envs.popgym.make_popgym_env``) when it is there,
otherwise from the ``popgym`` package directly with the same wrappers.

Each (task, seed, budget) row is appended to ``--csv`` as soon as it is
measured, by writing a new file beside it and renaming it over the old one,
so a run killed at any point loses only the training in progress; rows
already in the file (same task, seed, budget and settings) are skipped, so
the same command resumes.  Runs go seed by seed across the tasks (seed 0 of
every task, then seed 1, ...), one at a time, torch on one thread;
``--shard K/N`` makes a process take every N-th run from the K-th, so N
processes (one per core) can share one CSV (appends take a file lock).

Then prints one table: per task and budget, the mean over the seeds in the
file ± its 95% confidence half-width (Student t), the seeds named and each
seed's figure.
"""

from __future__ import annotations

import argparse
import csv
import io
import os
import sys
import tempfile
import time
from contextlib import contextmanager
from importlib import metadata
from pathlib import Path
from typing import Any, Iterable, Sequence

import gymnasium as gym
import numpy as np
from gymnasium import spaces

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_CSV = ROOT / "docs" / "results" / "popgym" / "deep_baseline.csv"

#: POPGym's Easy tasks whose observations are discrete (the Labyrinths also need mazelib), the
#: two diagnostic tasks of the issue's first target first.
DISCRETE_EASY_TASKS = (
    "RepeatFirstEasy", "RepeatPreviousEasy", "AutoencodeEasy", "CountRecallEasy", "MultiarmedBanditEasy",
    "HigherLowerEasy", "BattleshipEasy", "ConcentrationEasy", "MineSweeperEasy",
    "LabyrinthEscapeEasy", "LabyrinthExploreEasy",
)
DEFAULT_BUDGETS = (10_000, 100_000)
DEFAULT_SEEDS = tuple(range(10))
#: as ibrl.experiment.evaluation.EvalSettings.seed_offset: evaluation episode k of seed s resets with
#: EvalSettings().first_seed(s) + k = EVAL_SEED_OFFSET + s * EVAL_SEED_STRIDE + k (written out, not imported:
#: the script also runs on popgym's own wrappers without ibrl; a test holds the two equal)
EVAL_SEED_OFFSET = 1_000_000
EVAL_SEED_STRIDE = 10_000

#: RecurrentPPO's settings: sb3-contrib 2.9's defaults, written out so the CSV and the page say them.
#: POPGym's own PPO settings (65,536 steps per update, minibatches of 8,192) give fewer
#: than two updates in 10^5 steps, so they are not used at these budgets.
HYPERPARAMETERS: dict[str, Any] = {
    "policy": "MlpLstmPolicy", "n_envs": 1, "learning_rate": 3e-4, "n_steps": 128, "batch_size": 128,
    "n_epochs": 10, "gamma": 0.99, "gae_lambda": 0.95, "clip_range": 0.2, "ent_coef": 0.0, "vf_coef": 0.5,
    "max_grad_norm": 0.5, "lstm_hidden_size": 256, "n_lstm_layers": 1, "shared_lstm": False,
    "enable_critic_lstm": True, "net_arch": "sb3 default (64, 64 actor and critic)",
}
#: the settings' short name in the CSV (a row is skipped only when it was measured with the same)
SETTINGS = "sb3c-defaults"

#: ``--settings small``: what a profile of the defaults says buys the most time per env step.
#: sb3-contrib steps the LSTM through each training sequence one time step at a time (every
#: sequence starts at an episode start), so an update costs about the same per minibatch
#: whatever its width or the LSTM's size: the cost is the number of minibatch gradient steps
#: (10 epochs x 1 minibatch per 128-step rollout under the defaults, ~85% of the time). Here
#: 16 envs in a DummyVecEnv share each rollout forward pass (2,048 steps per rollout), and
#: each rollout is 2 epochs of 2 minibatches of 1,024 steps; the LSTM has 64 units. Chosen
#: on seeds 100 and 101 only (docs/results/popgym/deep_baseline.md).
SMALL: dict[str, Any] = {**HYPERPARAMETERS, "n_envs": 16, "batch_size": 1024, "n_epochs": 2,
                         "lstm_hidden_size": 64}
#: ``--settings trained``: many more gradient steps per env step than ``small``, made affordable by
#: running the LSTM over each training sequence in one call (:func:`whole_sequence_policy`; the same
#: function as sb3-contrib's per-step loop, tested). 8 envs x 64 steps = 512 steps per rollout, 4 epochs
#: of 2 minibatches of 256: 8 gradient steps per 512 env steps, 1,568 in 10^5 (``small``: 196).
#: Chosen over one other candidate on seeds 100-102 only (docs/results/popgym/select_deep.py, deep_baseline.md).
TRAINED: dict[str, Any] = {**HYPERPARAMETERS, "n_envs": 8, "n_steps": 64, "batch_size": 256, "n_epochs": 4,
                           "learning_rate": 1e-3, "lstm_hidden_size": 128, "whole_sequence_lstm": True}
#: ``--settings`` name -> RecurrentPPO's settings; the name goes into the CSV's ``settings`` column
PROFILES: dict[str, dict[str, Any]] = {SETTINGS: HYPERPARAMETERS, "small": SMALL, "trained": TRAINED}

COLUMNS = (
    "task", "seed", "budget", "env_steps", "normalised_return_mean", "normalised_return_std", "solved_fraction",
    "eval_episodes", "train_seconds", "settings", "env_adapter", "sb3_contrib", "stable_baselines3", "torch",
    "popgym",
)


# ------------------------------------------------------------------------------------------ envs
class FirstStepFlag(gym.Wrapper):
    """POPGym's ``Antialias`` flag appended to the observation: ``Tuple(..., Discrete(2))``, 1 on the reset one.

    Written here rather than taken from popgym because popgym's wrapper
    accepts only popgym envs, and ibrl's adapter returns gymnasium wrappers.
    """

    def __init__(self, env: gym.Env):
        super().__init__(env)
        inner = env.observation_space
        self._is_tuple = isinstance(inner, spaces.Tuple)
        parts = tuple(inner.spaces) if self._is_tuple else (inner,)
        self.observation_space = spaces.Tuple(parts + (spaces.Discrete(2),))

    def _with(self, obs, flag: int) -> tuple:
        return (tuple(obs) if self._is_tuple else (obs,)) + (flag,)

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        return self._with(obs, 1), info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        return self._with(obs, 0), reward, terminated, truncated, info


def env_adapter() -> str:
    """``"ibrl"`` when ibrl's POPGym adapter is importable, else ``"popgym"`` (the package's own wrappers)."""
    try:
        from ibrl.envs.popgym import make_popgym_env  # noqa: F401
    except ImportError:
        return "popgym"
    return "ibrl"


def easy_discrete_tasks() -> list[str]:
    """POPGym's Easy tasks with discrete observations: ibrl's list when its adapter is there, else ours."""
    if env_adapter() == "ibrl":
        from ibrl.envs.popgym import task_names

        return task_names(tier="Easy", discrete_observation=True)
    return list(DISCRETE_EASY_TASKS)


def make_task_env(task: str, adapter: str | None = None):
    """The env the LSTM sees for ``task``: observation, previous action and first-step flag, one-hot.

    ``adapter``: ``"ibrl"`` (ibrl's POPGym adapter) or ``"popgym"`` (the
    package's own wrappers); ``None`` takes :func:`env_adapter`'s answer.
    Both give the same observations and actions.
    """
    from gymnasium.wrappers import FlattenObservation

    if (adapter or env_adapter()) == "ibrl":
        from ibrl.envs.popgym import make_popgym_env

        env = make_popgym_env(task, previous_action=True)
    else:
        import popgym.envs
        from popgym.wrappers import DiscreteAction, PreviousAction

        cls = getattr(popgym.envs, task, None)
        if cls is None or not isinstance(cls, type):
            raise SystemExit(f"--tasks: {task!r} is not a popgym env class")
        env = PreviousAction(cls())
        if isinstance(env.action_space, spaces.MultiDiscrete):
            env = DiscreteAction(env)
    return FlattenObservation(FirstStepFlag(env))


# ------------------------------------------------------------------------------------- policy
def whole_sequence_policy():
    """sb3-contrib's ``RecurrentActorCriticPolicy`` with the LSTM run over each training sequence in one call.

    sb3-contrib cuts the rollout into sequences at episode starts, so in an
    update every sequence has its episode start (if any) at its first step,
    and sb3-contrib's ``_process_sequence`` then steps the LSTM one time step
    at a time in Python (its one-call path applies only when no step starts an
    episode). Zeroing the states of the sequences that start an episode and
    then running the LSTM over the whole sequence is the same function
    (padding comes after each sequence's last step, so it changes no real
    output); sequences with a later start fall back to sb3-contrib's loop.
    Built on call, so that importing this script needs no torch.
    """
    import torch as th
    from sb3_contrib.common.recurrent.policies import RecurrentActorCriticPolicy

    class WholeSequenceLstmPolicy(RecurrentActorCriticPolicy):
        @staticmethod
        def _process_sequence(features, lstm_states, episode_starts, lstm):
            n_seq = lstm_states[0].shape[1]
            starts = episode_starts.reshape((n_seq, -1)).swapaxes(0, 1)
            if starts.shape[0] == 1 or not th.all(starts[1:] == 0.0):
                return RecurrentActorCriticPolicy._process_sequence(features, lstm_states, episode_starts, lstm)
            keep = (1.0 - starts[0]).view(1, n_seq, 1)
            sequence = features.reshape((n_seq, -1, lstm.input_size)).swapaxes(0, 1)
            output, states = lstm(sequence, (lstm_states[0] * keep, lstm_states[1] * keep))
            return th.flatten(output.transpose(0, 1), start_dim=0, end_dim=1), states

    return WholeSequenceLstmPolicy


# ------------------------------------------------------------------------------------ evaluation
def evaluate(model: Any, task: str, seed: int, episodes: int) -> np.ndarray:
    """The undiscounted returns of ``episodes`` greedy episodes of ``model`` on a fresh env for ``task``.

    ``model`` is anything with sb3's recurrent ``predict(obs, state,
    episode_start, deterministic)``; episode ``k`` resets with seed
    ``EVAL_SEED_OFFSET + seed * EVAL_SEED_STRIDE + k`` (as ibrl's runs), and the recurrent state starts afresh
    at each episode.  The global numpy (and torch) random states are left as
    they were found, whatever the env or the model draws from them (popgym's
    ``Deck`` falls back to numpy's global generator when it is given none):
    sb3 draws its minibatches from numpy's, so an evaluation between two
    budgets must not change the training after it, or a resumed run would
    not repeat the run it resumes.
    """
    np_state = np.random.get_state()
    torch = sys.modules.get("torch")
    torch_state = torch.get_rng_state() if torch is not None else None
    try:
        return _play(model, task, seed, episodes)
    finally:
        np.random.set_state(np_state)
        if torch_state is not None:
            torch.set_rng_state(torch_state)


def _play(model: Any, task: str, seed: int, episodes: int) -> np.ndarray:
    env = make_task_env(task)
    returns = np.empty(episodes)
    for k in range(episodes):
        obs, _ = env.reset(seed=EVAL_SEED_OFFSET + seed * EVAL_SEED_STRIDE + k)
        state, start, total, done = None, np.ones((1,), dtype=bool), 0.0, False
        while not done:
            action, state = model.predict(obs[None], state=state, episode_start=start, deterministic=True)
            obs, reward, terminated, truncated, _ = env.step(int(np.asarray(action).reshape(-1)[0]))
            total += float(reward)
            start = np.zeros((1,), dtype=bool)
            done = terminated or truncated
        returns[k] = total
    env.close()
    return returns


# ----------------------------------------------------------------------------------------- CSV
def versions() -> dict[str, str]:
    out = {}
    for name, dist in (("sb3_contrib", "sb3-contrib"), ("stable_baselines3", "stable-baselines3"),
                       ("torch", "torch"), ("popgym", "popgym")):
        try:
            out[name] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            out[name] = ""
    return out


def read_rows(path: Path) -> list[dict[str, str]]:
    if not path.exists():
        return []
    with path.open(newline="") as fh:
        return list(csv.DictReader(fh))


@contextmanager
def _exclusive(path: Path):
    """Hold an exclusive lock beside ``path`` (where ``fcntl`` exists), so that ``--shard`` processes
    sharing one CSV never lose each other's rows between reading the file and replacing it."""
    try:
        import fcntl
    except ImportError:  # not POSIX: one process per CSV
        yield
        return
    fd = os.open(path.parent, os.O_RDONLY)  # the folder's lock: no lock file left beside the results
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)  # closing releases the lock


def append_row(path: Path, row: dict[str, Any]) -> None:
    """Add ``row`` to the CSV at ``path`` atomically: the old rows and the new one go to a temporary file
    in the same folder, which then replaces ``path`` (a kill leaves either the old file or the new one)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with _exclusive(path):
        _rewrite(path, read_rows(path) + [{k: str(v) for k, v in row.items()}])


def _rewrite(path: Path, rows: list[dict[str, str]]) -> None:
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=COLUMNS, lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        if hasattr(os, "fchmod"):  # mkstemp makes the file private (0600): give the CSV a plain file's mode
            umask = os.umask(0)
            os.umask(umask)
            os.fchmod(fd, 0o666 & ~umask)
        with os.fdopen(fd, "w", newline="") as fh:
            fh.write(buf.getvalue())
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def done_keys(rows: Iterable[dict[str, str]], eval_episodes: int,
              settings: str = SETTINGS) -> set[tuple[str, int, int]]:
    """The (task, seed, budget) rows already measured with ``settings`` and ``eval_episodes`` episodes."""
    return {(r["task"], int(r["seed"]), int(r["budget"])) for r in rows
            if r["settings"] == settings and int(r["eval_episodes"]) == eval_episodes}


# ---------------------------------------------------------------------------------------- runs
def train_and_evaluate(task: str, seed: int, budgets: Sequence[int], eval_episodes: int, path: Path,
                       skip: set[tuple[str, int, int]], profile: str = SETTINGS) -> None:
    """One RecurrentPPO run on ``task`` with ``seed`` and the settings ``PROFILES[profile]``: the rows of
    ``budgets`` not in ``skip``, appended to ``path``."""
    import torch
    from sb3_contrib import RecurrentPPO
    from stable_baselines3.common.utils import set_random_seed
    from stable_baselines3.common.vec_env import DummyVecEnv

    wanted = sorted(b for b in budgets if (task, seed, b) not in skip)
    if not wanted:
        return
    hyper = PROFILES[profile]
    torch.set_num_threads(1)
    set_random_seed(seed)
    if hyper["n_envs"] == 1:  # as the defaults' rows were made: sb3 wraps the one env itself
        env = make_task_env(task)
        env.reset(seed=seed)
    else:  # sb3 seeds env i with seed + i at the first reset
        env = DummyVecEnv([lambda: make_task_env(task)] * hyper["n_envs"])
    settings = {k: v for k, v in hyper.items() if k not in ("policy", "n_envs", "net_arch", "whole_sequence_lstm")}
    policy_kwargs = {k: settings.pop(k) for k in ("lstm_hidden_size", "n_lstm_layers", "shared_lstm",
                                                   "enable_critic_lstm")}
    policy = whole_sequence_policy() if hyper.get("whole_sequence_lstm") else hyper["policy"]
    model = RecurrentPPO(policy, env, seed=seed, device="cpu", verbose=0,
                         policy_kwargs=policy_kwargs, **settings)
    adapter, libs, trained = env_adapter(), versions(), 0.0
    for budget in sorted(budgets):
        if budget > max(wanted):
            break
        start = time.perf_counter()
        # learn() collects whole rollouts of n_steps x n_envs, so env_steps may pass the budget by less
        if budget > model.num_timesteps:
            model.learn(total_timesteps=budget - model.num_timesteps, reset_num_timesteps=False)
        trained += time.perf_counter() - start
        if budget not in wanted:
            continue
        returns = evaluate(model, task, seed, eval_episodes)
        row = {"task": task, "seed": seed, "budget": budget, "env_steps": model.num_timesteps,
               "normalised_return_mean": f"{returns.mean():.4f}", "normalised_return_std": f"{returns.std():.4f}",
               "solved_fraction": f"{np.mean(returns > 1 - 1e-6):.3f}", "eval_episodes": eval_episodes,
               "train_seconds": f"{trained:.0f}", "settings": profile, "env_adapter": adapter, **libs}
        append_row(path, row)
        print(f"{task} seed {seed} budget {budget}: {returns.mean():.3f} "
              f"({model.num_timesteps} steps, {trained:.0f} s)", flush=True)


# --------------------------------------------------------------------------------------- table
def half_width(values: np.ndarray) -> float:
    """The 95% confidence half-width of the mean of ``values`` (Student t, n - 1 degrees of freedom)."""
    from scipy import stats

    n = len(values)
    return float(stats.t.ppf(0.975, n - 1) * np.std(values, ddof=1) / np.sqrt(n))


def table(rows: Sequence[dict[str, str]], markdown: bool = False) -> str:
    """Per task, settings and budget: the mean over seeds of the normalised return ± its 95% half-width,
    the seeds, each seed's."""
    groups: dict[tuple[str, str, int], list[dict[str, str]]] = {}
    for r in rows:
        groups.setdefault((r["task"], r["settings"], int(r["budget"])), []).append(r)
    order = {t: i for i, t in enumerate(DISCRETE_EASY_TASKS)}
    head = ("task", "settings", "env steps", "normalised return", "seeds", "per seed")
    lines = []
    for (task, profile, budget), rs in sorted(groups.items(), key=lambda kv: (order.get(kv[0][0], 99), kv[0])):
        rs = sorted(rs, key=lambda r: int(r["seed"]))
        vals = np.array([float(r["normalised_return_mean"]) for r in rs])
        spread = f" ± {half_width(vals):.3f}" if len(vals) > 1 else ""
        seeds = ",".join(r["seed"] for r in rs)
        per_seed = " ".join(f"{v:.2f}" for v in vals)
        label = {10 ** 4: "10⁴", 10 ** 5: "10⁵", 10 ** 6: "10⁶"}.get(budget, f"{budget:,}")
        lines.append((task, profile, label, f"{vals.mean():.3f}{spread}", seeds, per_seed))
    if markdown:
        out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        out += ["| " + " | ".join(line) + " |" for line in lines]
        return "\n".join(out)
    widths = [max(len(x) for x in col) for col in zip(head, *lines)]
    fmt = "  ".join(f"{{:<{w}}}" for w in widths)
    return "\n".join([fmt.format(*head)] + [fmt.format(*line) for line in lines])


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--tasks", nargs="+", default=list(DISCRETE_EASY_TASKS[:2]),
                        help="POPGym task names; 'easy' for every Easy task with discrete observations")
    parser.add_argument("--budgets", nargs="+", type=int, default=list(DEFAULT_BUDGETS))
    parser.add_argument("--seeds", nargs="+", type=int, default=list(DEFAULT_SEEDS))
    parser.add_argument("--eval-episodes", type=int, default=100)
    parser.add_argument("--settings", choices=sorted(PROFILES), default=SETTINGS,
                        help="RecurrentPPO's settings: sb3-contrib's defaults, 'small' (cheaper per env step) or "
                             "'trained' (more gradient steps per env step at small's cost)")
    parser.add_argument("--csv", type=Path, default=DEFAULT_CSV)
    parser.add_argument("--shard", default="0/1", metavar="K/N",
                        help="run only the K-th of every N (seed, task) runs, for N processes sharing one CSV")
    parser.add_argument("--table-only", action="store_true", help="print the table of --csv, train nothing")
    parser.add_argument("--markdown", action="store_true", help="print the table as Markdown")
    args = parser.parse_args(argv)
    if min(args.budgets) < 1 or args.eval_episodes < 1:
        parser.error("--budgets and --eval-episodes must be >= 1")
    try:
        shard, shards = (int(x) for x in args.shard.split("/"))
        if not 0 <= shard < shards:
            raise ValueError
    except ValueError:
        parser.error(f"--shard takes K/N with 0 <= K < N, got {args.shard!r}")
    if args.tasks == ["easy"]:
        args.tasks = easy_discrete_tasks()
    if not args.table_only:
        runs = [(task, seed) for seed in args.seeds for task in args.tasks]
        for task, seed in runs[shard::shards]:
            skip = done_keys(read_rows(args.csv), args.eval_episodes, args.settings)
            train_and_evaluate(task, seed, args.budgets, args.eval_episodes, args.csv, skip, args.settings)
    rows = [r for r in read_rows(args.csv) if r["task"] in args.tasks or args.table_only]
    if rows:
        print(f"\nRecurrentPPO on POPGym, greedy evaluation, {args.csv}:")
        print(table(rows, markdown=args.markdown))
    return 0


if __name__ == "__main__":
    sys.exit(main())
