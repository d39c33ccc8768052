"""The train/evaluate loop shared by every agent and env (Hydra-free: ``run(cfg, out_dir)``).

One training step::

    decision = arbiter.decide(obs, info, proposal)      # info of the previous step
    obs, reward, terminated, truncated, info = env.step(decision.action)
    learner_reward = arbiter.reflex_penalty if decision.overridden else reward
    vetoed, proposal = proposal, agent.step(obs, learner_reward, terminated, truncated, decision.action)
    if arbiter.penalise_proposal and decision.overridden and decision.action != vetoed:
        agent.learn_from_suppressed(vetoed, arbiter.reflex_penalty)   # opt-in, off by default

Every ``train.eval_interval`` steps a greedy, non-learning copy of the agent
(``agent.frozen_copy()``) is evaluated on a separate env, so training is
unaffected; with ``env.unwrapped.evaluation_starts`` each evaluation
episode starts from one of them.  Logs, checkpoint, figures and plots go to
the output directory (see :func:`run`).  The loop checks its stop flag only
between steps, so a Ctrl-C checkpoint is always a consistent state.
"""

from __future__ import annotations

import copy
import logging
import math
import signal
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import DictConfig, OmegaConf

from ibrl.core.errors import ConfigError, IbrlError
from ibrl.core.persistence import atomic_write_text
from ibrl.experiment import checkpoint as ckpt
from ibrl.experiment.build import build_agent, build_arbiter, build_env
from ibrl.experiment.figures import EvalEpisode, generic_figures, hook_for, info_keys_to_keep, steps_to_criterion
from ibrl.experiment.logs import EPISODE_FIELDS, write_csv, write_json

log = logging.getLogger(__name__)

TIMING_KEYS = ("wall_seconds", "steps_per_second")


class RunError(IbrlError, RuntimeError):
    """The run could not go on (a NaN reward, an env error); what was written stays valid."""


class Interrupted(Exception):
    """Ctrl-C (SIGINT) or SIGTERM asked the run to stop at the next step boundary."""


@dataclass
class RunState:
    """Everything about the loop that is not the agent, the env or the arbiter."""

    step: int = 0
    episode: int = 0  # completed training episodes
    in_episode: bool = False
    env_seeded: bool = False
    obs: Any = None
    info: dict = field(default_factory=dict)
    proposal: int | None = None
    ep_return: float = 0.0
    ep_learner_return: float = 0.0
    ep_length: int = 0
    ep_reflex: int = 0
    ep_collisions: int = 0
    reflex_activations: int = 0
    collisions: int = 0
    episode_rows: list = field(default_factory=list)
    eval_rows: list = field(default_factory=list)
    wall_seconds: float = 0.0
    invocations: int = 0


def agent_step(agent, obs, reward, terminated, truncated, executed_action, info):
    """``agent.step``; agents that set ``uses_info`` (hand-coded behaviours) also get ``info``."""
    if getattr(agent, "uses_info", False):
        return agent.step(obs, reward, terminated, truncated, executed_action, info=info)
    return agent.step(obs, reward, terminated, truncated, executed_action)


def frozen(agent, greedy: bool):
    """A non-learning copy for evaluation (greedy unless asked otherwise)."""
    clone = agent.frozen_copy() if hasattr(agent, "frozen_copy") else copy.deepcopy(agent)
    clone.learning = False
    clone.greedy = bool(greedy)
    return clone


def _finite_reward(reward, where: str) -> float:
    try:
        r = float(reward)
    except (TypeError, ValueError):
        raise RunError(f"{where}: the env returned a non-numeric reward {reward!r}") from None
    if not math.isfinite(r):
        raise RunError(f"{where}: the env returned reward {reward!r}; the run stops here "
                       "(logs and the last checkpoint are valid)")
    return r


def evaluate(agent, env, arbiter, eval_cfg, seed: int, n_episodes: int) -> list[EvalEpisode]:
    """Run evaluation episodes of a frozen copy of ``agent`` on ``env`` (reset with explicit seeds)."""
    player = frozen(agent, eval_cfg.greedy)
    arbiter = copy.deepcopy(arbiter)
    starts = list(getattr(env.unwrapped, "evaluation_starts", None) or []) if eval_cfg.use_starts else []
    if starts:
        n_episodes = len(starts)
    keep = info_keys_to_keep(env)
    cap = eval_cfg.max_steps
    penalty = arbiter_penalty(arbiter)
    episodes = []
    for k in range(n_episodes):
        start = starts[k] if starts else None
        options = {"start": start} if start is not None else None
        obs, info = env.reset(seed=seed + int(eval_cfg.seed_offset) + k, options=options)
        ep = EvalEpisode(start=start)
        ep.infos.append(_keep(info, keep))
        proposal = player.begin_episode(obs, info)
        while cap is None or ep.length < cap:
            decision = arbiter.decide(obs, info, proposal)
            obs, reward, terminated, truncated, info = env.step(decision.action)
            reward = _finite_reward(reward, f"evaluation episode {k}, step {ep.length}")
            ep.actions.append(decision.action)
            ep.rewards.append(reward)
            ep.layers.append(decision.layer)
            ep.infos.append(_keep(info, keep))
            ep.collisions += bool(info.get("collision", False))
            learner_reward = penalty if (decision.overridden and penalty is not None) else reward
            proposal = agent_step(player, obs, learner_reward, terminated, truncated, decision.action, info)
            if hasattr(player, "neighbourhood_diagnostics"):  # aliasing diagnostics (figures: neighbour_purity)
                ep.diagnostics.append(player.neighbourhood_diagnostics())
            if terminated or truncated:
                break
        episodes.append(ep)
    return episodes


def _keep(info: dict, keys) -> dict:
    if keys is None:
        return dict(info)
    return {k: info[k] for k in keys if k in info}


def arbiter_penalty(arbiter) -> float | None:
    return getattr(arbiter, "reflex_penalty", None)


class _StopFlag:
    """SIGINT/SIGTERM set a flag checked between steps; a second Ctrl-C interrupts at once."""

    def __init__(self):
        self.reason: str | None = None
        self._previous = {}

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                try:
                    self._previous[sig] = signal.signal(sig, self._handle)
                except (ValueError, OSError):  # pragma: no cover - exotic hosts
                    pass
        return self

    def _handle(self, signum, frame):
        if self.reason is not None and signum == signal.SIGINT:
            raise KeyboardInterrupt
        self.reason = signal.Signals(signum).name
        log.warning("%s received: stopping after this step and writing a checkpoint (Ctrl-C again to abort)",
                    self.reason)

    def __exit__(self, *exc):
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
        return False


#: run settings that must be integers >= a bound: (key, lowest value, null allowed)
_INTEGER_SETTINGS = (
    ("seed", 0, False), ("train.steps", 0, False), ("train.eval_interval", 0, False),
    ("train.checkpoint_interval", 0, False), ("train.log_interval", 0, False), ("train.eval_episodes", 1, True),
    ("train.stop_at", 0, True), ("eval.episodes", 1, False), ("eval.max_steps", 1, True),
)


def check_run_settings(cfg: DictConfig) -> None:
    """Out-of-range ``seed``, ``train.*`` and ``eval.*`` values raise ConfigError naming each key, before a run starts.

    (The schema checks types; the boxes check their own parameters when built.)
    """
    problems = []
    for key, low, nullable in _INTEGER_SETTINGS:
        value = OmegaConf.select(cfg, key, default=None)
        if value is None and nullable:
            continue
        if isinstance(value, bool) or not isinstance(value, int) or value < low:
            problems.append(f"{key} must be an integer >= {low}{' or null' if nullable else ''}, got {value!r}")
    radius = OmegaConf.select(cfg, "eval.reach_radius_mm", default=None)
    if radius is not None and not (isinstance(radius, (int, float)) and math.isfinite(radius) and radius > 0):
        problems.append(f"eval.reach_radius_mm must be a positive number of mm, got {radius!r}")
    if problems:
        raise ConfigError("bad run settings: " + "; ".join(problems))


class Run:
    """One training run writing into ``out_dir``; ``checkpoint`` (a loaded payload) resumes one."""

    def __init__(self, cfg: DictConfig, out_dir: Path, checkpoint: dict | None = None):
        self.out = Path(out_dir)
        self.out.mkdir(parents=True, exist_ok=True)
        try:
            self._build(cfg, checkpoint)
        except Exception as exc:
            if checkpoint is not None:
                raise  # a failed resume leaves the stopped run's own status and checkpoint alone
            # Leave a trace in the run folder: ibrl-report lists the run with this reason.
            write_json(self.out / "status.json", {"status": "failed", "step": 0,
                                                  "error": f"building the run: {type(exc).__name__}: {exc}"})
            raise

    def _build(self, cfg: DictConfig, checkpoint: dict | None) -> None:
        check_run_settings(cfg)
        self.cfg = cfg
        self.eval_env = build_env(cfg.env)
        if checkpoint is None:
            self.env = build_env(cfg.env)
            self.agent = build_agent(cfg.agent, self.env, cfg.seed)
            self.arbiter = build_arbiter(cfg.arbiter)
            self.state = RunState()
            self.env.action_space.seed(int(cfg.seed))
        else:
            self.agent = checkpoint["agent"]
            self.arbiter = checkpoint["arbiter"]
            self.state = checkpoint["state"]
            self.env = checkpoint["env"]
            if self.env is None:  # the env could not be pickled: fresh env, same RNG, fresh episode
                self.env = build_env(cfg.env)
                if checkpoint.get("env_rng_state") is not None:
                    self.env.unwrapped.np_random.bit_generator.state = checkpoint["env_rng_state"]
                self.state.env_seeded = True
                if self.state.in_episode:
                    log.warning("resuming at a fresh episode: the env could not be checkpointed mid-episode")
                    self.state.in_episode = False
        self.arbiter.reflex_penalty = cfg.arbiter.get("reflex_penalty")
        self.penalise_proposal = bool(cfg.arbiter.get("penalise_proposal", False))
        if self.penalise_proposal and not hasattr(self.agent, "learn_from_suppressed"):
            log.info("arbiter.penalise_proposal: %s has no learn_from_suppressed; nothing to credit",
                        type(self.agent).__name__)
            self.penalise_proposal = False
        self._stop = _StopFlag()

    # ------------------------------------------------------------- outputs
    @property
    def title(self) -> str:
        agent = str(self.cfg.agent.get("_target_", "agent")).rsplit(".", 1)[-1]
        return f"{self.cfg.experiment.name}: {agent} on {self.cfg.env.get('id', '?')} (seed {self.cfg.seed})"

    def config_dict(self) -> dict:
        return OmegaConf.to_container(self.cfg, resolve=True)

    def write_status(self, status: str, **extra) -> None:
        write_json(self.out / "status.json", {"status": status, "step": self.state.step,
                                              "train_steps": int(self.cfg.train.steps), **extra})

    def write_logs(self) -> None:
        write_csv(self.out / "episodes.csv", self.state.episode_rows, EPISODE_FIELDS)
        if self.state.eval_rows:
            write_csv(self.out / "evaluations.csv", self.state.eval_rows)

    def write_checkpoint(self) -> None:
        if not self.cfg.output.checkpoint:
            return
        self.write_logs()  # logs first: a checkpoint never points past what the logs hold
        ckpt.save_checkpoint(self.out / ckpt.FILENAME, config=self.config_dict(), agent=self.agent, env=self.env,
                             arbiter=self.arbiter, state=self.state)

    # ---------------------------------------------------------------- loop
    def _begin_episode(self) -> None:
        s = self.state
        seed = None if s.env_seeded else int(self.cfg.seed)
        s.obs, s.info = self.env.reset(seed=seed)
        s.env_seeded = True
        s.proposal = self.agent.begin_episode(s.obs, s.info)
        s.in_episode = True
        s.ep_return = s.ep_learner_return = 0.0
        s.ep_length = s.ep_reflex = s.ep_collisions = 0

    def _end_episode(self, complete: bool) -> None:
        s = self.state
        s.episode_rows.append({
            "step": s.step, "episode": s.episode, "return": s.ep_return, "length": s.ep_length,
            "learner_return": s.ep_learner_return, "reflex_activations": s.ep_reflex,
            "collisions": s.ep_collisions, "complete": int(complete),
        })
        if complete:
            s.episode += 1
        s.in_episode = False

    def _train_step(self) -> None:
        s = self.state
        if not s.in_episode:
            self._begin_episode()
        decision = self.arbiter.decide(s.obs, s.info, s.proposal)
        try:
            obs, reward, terminated, truncated, info = self.env.step(decision.action)
        except Exception as exc:
            raise RunError(f"training step {s.step} (episode {s.episode}): env.step({decision.action}) failed: "
                           f"{type(exc).__name__}: {exc}") from exc
        reward = _finite_reward(reward, f"training step {s.step} (episode {s.episode})")
        penalty = self.arbiter.reflex_penalty
        learner_reward = penalty if (decision.overridden and penalty is not None) else reward
        vetoed = s.proposal
        s.proposal = agent_step(self.agent, obs, learner_reward, terminated, truncated, decision.action, info)
        if (self.penalise_proposal and decision.overridden and penalty is not None and vetoed is not None
                and vetoed != decision.action):
            # The chain holds the executed turn; tell the learner its own proposal summoned the reflex.
            self.agent.learn_from_suppressed(vetoed, penalty)
        s.step += 1
        s.ep_length += 1
        s.ep_return += reward
        s.ep_learner_return += learner_reward
        if decision.overridden:
            s.ep_reflex += 1
            s.reflex_activations += 1
        if info.get("collision", False):
            s.ep_collisions += 1
            s.collisions += 1
        s.obs, s.info = obs, info
        if terminated or truncated:
            self._end_episode(complete=True)

    def _evaluate(self, n_episodes: int) -> tuple[list[EvalEpisode], dict]:
        episodes = evaluate(self.agent, self.eval_env, self.arbiter, self.cfg.eval, int(self.cfg.seed), n_episodes)
        figures = generic_figures(episodes)
        hook = hook_for(self.eval_env, episodes)
        if hook is not None:
            figures.update(hook.figures(self.eval_env, episodes, float(self.cfg.eval.reach_radius_mm)))
        return episodes, figures

    def _periodic_eval(self, final: bool = False) -> tuple[list[EvalEpisode], dict]:
        train = self.cfg.train
        n = self.cfg.eval.episodes if final or train.eval_episodes is None else train.eval_episodes
        episodes, figures = self._evaluate(int(n))
        self.state.eval_rows.append({"step": self.state.step, "final": int(final), **figures})
        log.info("eval at step %d: return %.3f ± %.3f over %d episodes", self.state.step,
                 figures["eval_return_mean"], figures["eval_return_std"], figures["eval_episodes"])
        return episodes, figures

    def _log_progress(self, started: float, steps_at_start: int) -> None:
        s = self.state
        recent = [r["return"] for r in s.episode_rows[-10:] if r["complete"]]
        rate = (s.step - steps_at_start) / max(time.perf_counter() - started, 1e-9)
        log.info("step %d/%d: %d episodes, last-10 mean return %s, reflex %d, collisions %d, %.0f steps/s",
                 s.step, self.cfg.train.steps, s.episode, f"{np.mean(recent):.3f}" if recent else "n/a",
                 s.reflex_activations, s.collisions, rate)

    def execute(self) -> dict | None:
        """Train, evaluate, write everything; returns the final figures (``None`` if stopped early)."""
        cfg, s = self.cfg, self.state
        total = int(cfg.train.steps)
        stop_at = cfg.train.stop_at
        s.invocations += 1
        atomic_write_text(self.out / "config.yaml", OmegaConf.to_yaml(self.cfg, resolve=True))
        self.write_status("running")
        started, steps_at_start = time.perf_counter(), s.step
        log.info("%s: training %d steps%s into %s", self.title, total,
                 f" (resuming at step {s.step})" if s.step else "", self.out)
        bar = _progress_bar(cfg.train.progress, total, s.step)
        interval = int(cfg.train.eval_interval or 0)
        if interval and 0 < s.step < total and s.step % interval == 0 and \
                not any(r["step"] == s.step and not r.get("final") for r in s.eval_rows):
            # Extending a finished run: the periodic evaluation its end replaced by the final one.
            self._periodic_eval()
        try:
            with self._stop:
                while s.step < total:
                    if self._stop.reason is not None:
                        raise Interrupted(self._stop.reason)
                    if stop_at is not None and s.step >= int(stop_at):
                        break
                    self._train_step()
                    if bar is not None and s.step % 100 == 0:
                        bar.update(s.step - bar.n)
                    if cfg.train.log_interval and s.step % int(cfg.train.log_interval) == 0:
                        self._log_progress(started, steps_at_start)
                    if cfg.train.eval_interval and s.step % int(cfg.train.eval_interval) == 0 and s.step < total:
                        self._periodic_eval()
                    if cfg.train.checkpoint_interval and s.step % int(cfg.train.checkpoint_interval) == 0:
                        s.wall_seconds += time.perf_counter() - started
                        started, steps_at_start = time.perf_counter(), s.step
                        self.write_checkpoint()
        except (Interrupted, KeyboardInterrupt) as exc:
            consistent = isinstance(exc, Interrupted)
            s.wall_seconds += time.perf_counter() - started
            if consistent:
                self.write_checkpoint()
            self.write_logs()
            self.write_status("interrupted", checkpoint_step=s.step if consistent else None)
            log.warning("interrupted at step %d; %s", s.step,
                        f"checkpoint written: resume with `ibrl resume={self.out}`" if consistent
                        else "the last periodic checkpoint stays valid")
            raise SystemExit(130) from None
        except Exception as exc:
            self._record_failure(exc)
            raise
        finally:
            if bar is not None:
                bar.close()
        s.wall_seconds += time.perf_counter() - started
        if s.step < total:  # stopped at train.stop_at
            self.write_checkpoint()
            self.write_status("stopped", checkpoint_step=s.step)
            log.info("stopped at step %d of %d (train.stop_at); resume with `ibrl resume=%s`", s.step, total, self.out)
            return None
        try:
            return self._finish()
        except Exception as exc:  # e.g. a full disk while writing the final files
            self._record_failure(exc)
            raise

    def _record_failure(self, exc: BaseException) -> None:
        """Log the error, then write the logs and ``status.json`` as far as the disk allows.

        A write that fails here (a full disk) is logged, not raised, so the
        original error is the one reported; files written earlier (the last
        checkpoint, the logs) are atomic and stay valid.
        """
        log.error("run failed at step %d: %s", self.state.step, exc)
        for write in (self.write_logs, lambda: self.write_status("failed", error=f"{type(exc).__name__}: {exc}")):
            try:
                write()
            except OSError as write_error:
                log.error("could not record the failure: %s (the files written before stay valid)", write_error)

    def _finish(self) -> dict:
        s, cfg = self.state, self.cfg
        # Checkpoint while the cut episode is still open, so that extending the run later
        # (resume with a larger train.steps) continues it exactly like an uninterrupted run.
        self.write_checkpoint()
        if s.in_episode:
            self._end_episode(complete=False)  # for the logs: the last row is the cut episode
        episodes, figures = self._periodic_eval(final=True)
        metrics = {
            **figures,
            # the first evaluation step within 5% of the run's best evaluation return (figures.steps_to_criterion)
            "steps_to_criterion": steps_to_criterion(s.eval_rows),
            "eval_return_best": max((r["eval_return_mean"] for r in s.eval_rows
                                     if math.isfinite(r["eval_return_mean"])), default=math.nan),
            "train_steps": s.step,
            "train_episodes": s.episode,
            "train_reflex_activations": s.reflex_activations,
            "train_collisions": s.collisions,
            "wall_seconds": s.wall_seconds,
            "steps_per_second": s.step / s.wall_seconds if s.wall_seconds > 0 else math.nan,
        }
        self.write_logs()
        if cfg.output.plots:
            from ibrl.experiment.plots import learning_curve

            learning_curve(s.episode_rows, s.eval_rows, self.out / "learning_curve.png", self.title)
            hook = hook_for(self.eval_env, episodes)
            if hook is not None and hasattr(hook, "plots"):
                hook.plots(self.eval_env, episodes, self.out, self.title)
        write_json(self.out / "metrics.json", metrics)
        self.write_status("completed")
        log.info("done: %d steps in %.1f s (%.0f steps/s); eval return %.3f; outputs in %s", s.step, s.wall_seconds,
                 metrics["steps_per_second"], metrics["eval_return_mean"], self.out)
        return metrics


def _progress_bar(enabled: bool, total: int, initial: int):
    if not enabled or not sys.stderr.isatty():
        return None
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, unit="step", dynamic_ncols=True, mininterval=0.5)


def run(cfg: DictConfig, out_dir: Path) -> dict | None:
    """Train and evaluate as ``cfg`` says, writing into ``out_dir``; ``cfg.resume`` continues a run.

    Returns the final figures (also in ``metrics.json``), or ``None`` when the run
    stopped at ``train.stop_at``.
    """
    return Run(cfg, out_dir).execute()
