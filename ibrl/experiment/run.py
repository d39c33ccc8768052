"""A run from a composed config: build the parts, attach the output callbacks, drive the training loop.

Hydra-free: ``run(cfg, out_dir)`` runs a composed config (notebooks, tests);
the ``ibrl`` command (:mod:`ibrl.experiment.app`) calls it with Hydra's
output directory.  The loop itself is :class:`~ibrl.experiment.training.TrainingLoop`,
the same one :func:`ibrl.train` drives.
"""

from __future__ import annotations

import logging
import re
from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import DictConfig, OmegaConf

from ibrl.core.persistence import atomic_write_text
from ibrl.core.protocols import SuppressedLearner
from ibrl.envs import env_label
from ibrl.experiment.build import build_agent, build_arbiter, build_env
from ibrl.experiment.callbacks import ProgressBar, ProgressLog
from ibrl.experiment.checkpoint import restore_env
from ibrl.experiment.errors import Interrupted
from ibrl.experiment.evaluation import EvalSettings
from ibrl.experiment.logs import write_json
from ibrl.experiment.outputs import Checkpointer, EpisodeLogs, MetricsFile, Plots, StatusFile
from ibrl.experiment.settings import check_run_settings
from ibrl.experiment.training import INTERRUPTED, RunState, TrainingLoop

log = logging.getLogger(__name__)


def draw_seed() -> int:
    """A fresh seed from the OS's entropy (``seed: null``), in 0 .. 2**31 - 1."""
    return int(np.random.SeedSequence().entropy % (2**31))


def agent_label(cfg: DictConfig, out_dir: Path) -> str:
    """The agent's preset name (``wnnm``, ``nsm``): Hydra's choice recorded in ``out_dir/.hydra``, else its class."""
    hydra_file = Path(out_dir) / ".hydra" / "hydra.yaml"
    if hydra_file.exists():
        try:
            choice = OmegaConf.select(OmegaConf.load(hydra_file), "hydra.runtime.choices.agent", default=None)
        except Exception:  # an unreadable Hydra record only costs the nicer name
            choice = None
        if choice:
            return str(choice)
    return str(cfg.agent.get("_target_", "agent")).rsplit(".", 1)[-1]


def config_agent_name(cfg: DictConfig) -> str:
    """The agent's registry name read from the config alone (``mfec``, ``tabular_q``).

    An :class:`~ibrl.agents.InstanceAgent` is named after its metric (``wnnm``,
    ``nsm``, ``rbf``): the presets differ by it.  A class no registry knows
    gives its own name.
    """
    from hydra.utils import get_object

    from ibrl.agents import AGENTS
    from ibrl.core.registry import METRICS

    def registered(registry, target) -> str | None:
        try:
            obj = get_object(str(target))
        except Exception:  # noqa: BLE001 - an unknown target only costs the nicer name
            return None
        for n in registry.names():
            try:
                if registry.get(n) is obj:
                    return n
            except Exception:  # noqa: BLE001 - a plugin that fails to load is reported elsewhere, not here
                continue
        return None

    target = cfg.agent.get("_target_", "agent")
    name = registered(AGENTS, target)
    metric = cfg.get("metric")
    if name == "instance" and metric is not None and metric.get("_target_"):
        name = registered(METRICS, metric._target_) or name
    return name or str(target).rsplit(".", 1)[-1]


def experiment_name(cfg: DictConfig) -> str:
    """``experiment.name``, or when it is empty one derived from the env and the agent (``CartPole-v1_mfec``).

    Derived from the config alone (:func:`env_label`, :func:`config_agent_name`),
    so the command and ``run(cfg)`` name the same run alike.
    """
    name = OmegaConf.select(cfg, "experiment.name", default=None)
    return str(name) if name else f"{env_label(cfg.env)}_{config_agent_name(cfg)}"


def eval_settings(cfg: DictConfig) -> EvalSettings:
    e = cfg.eval
    figures = OmegaConf.to_container(e.figures, resolve=True) if e.get("figures") is not None else {}
    return EvalSettings(episodes=int(e.episodes), greedy=bool(e.greedy), max_steps=e.max_steps,
                        use_starts=bool(e.use_starts), seed_offset=int(e.seed_offset), figures=figures)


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
        if cfg.seed is None:
            cfg.seed = draw_seed()
            log.info("seed: null, drew seed %d (recorded in config.yaml and metrics.json)", cfg.seed)
        self.cfg = cfg
        self.eval_env = build_env(cfg.env)
        if checkpoint is None:
            env = build_env(cfg.env)
            agent = build_agent(cfg.agent, env, cfg.seed)
            arbiter = build_arbiter(cfg.arbiter)
            state = None
        else:  # the env from the config, its dynamic state from the checkpoint (ibrl.experiment.checkpoint)
            agent, arbiter, state = checkpoint["agent"], checkpoint["arbiter"], checkpoint["state"]
            env = build_env(cfg.env)
            if not restore_env(env, checkpoint["env"]):  # only its RNG: same generator, fresh episode
                state.env_seeded = True
                if state.in_episode:
                    log.warning("resuming at a fresh episode: the env could not be checkpointed mid-episode")
                    state.in_episode = False
        if arbiter.penalise_proposal and not isinstance(agent, SuppressedLearner):
            log.info("arbiter.penalise_proposal: %s has no learn_from_suppressed; nothing to credit",
                     type(agent).__name__)
        self.agent_name = agent_label(cfg, self.out)
        if not cfg.experiment.name:  # experiment=default: named after what runs (recorded in config.yaml)
            cfg.experiment.name = experiment_name(cfg)
        train = cfg.train
        self.logs = EpisodeLogs(self.out)
        self.status = StatusFile(self.out, {"train_steps": int(train.steps)})
        settings = eval_settings(cfg)
        callbacks = [
            ProgressBar() if train.progress else None,
            ProgressLog(int(train.log_interval)),
            self.logs,
            Checkpointer(self.out, self.config_dict(), int(train.checkpoint_interval), self.logs,
                         enabled=bool(cfg.output.checkpoint), seconds=float(train.get("checkpoint_seconds") or 0.0)),
            Plots(self.out, self.title, settings.figures) if cfg.output.plots else None,
            MetricsFile(self.out),
            self.status,
        ]
        self.loop = TrainingLoop(
            agent, env, int(train.steps), arbiter=arbiter, eval_env=self.eval_env,
            eval_interval=int(train.eval_interval), eval_episodes=train.eval_episodes, evaluation=settings,
            callbacks=[cb for cb in callbacks if cb is not None], seed=int(cfg.seed), state=state,
            pause_at=train.stop_at, eval_budget=train.get("eval_budget"))

    # ------------------------------------------------------------- outputs
    @property
    def state(self) -> RunState:
        return self.loop.state

    @property
    def agent(self):
        return self.loop.agent

    def title(self) -> str:
        return f"{self.agent_name} on {self.cfg.env.get('id', '?')} (seed {self.cfg.seed})"

    def config_dict(self) -> dict:
        return OmegaConf.to_container(self.cfg, resolve=True)

    def execute(self) -> dict | None:
        """Train, evaluate, write everything; returns the final figures (``None`` if stopped early)."""
        s = self.state
        atomic_write_text(self.out / "config.yaml", OmegaConf.to_yaml(self.cfg, resolve=True))
        log.info("%s (experiment %s): training %d steps%s into %s", self.title(), self.cfg.experiment.name,
                 self.loop.steps, f" (resuming at step {s.step})" if s.step else "", self.out)
        try:
            metrics = self.loop.run()
        except KeyboardInterrupt as exc:
            consistent = isinstance(exc, Interrupted) and self.loop.outcome == INTERRUPTED
            log.warning("interrupted at step %d; %s", s.step,
                        f"checkpoint written: resume with `ibrl resume={self.out}`" if consistent
                        else "the last periodic checkpoint stays valid")
            raise SystemExit(130) from None
        except Exception as exc:
            self._record_failure(exc)
            raise
        if metrics is None:  # paused at train.stop_at
            log.info("stopped at step %d of %d (train.stop_at); resume with `ibrl resume=%s`", s.step,
                     self.loop.steps, self.out)
            return None
        log.info("done: %d steps in %.1f s (%.0f training steps/s; evaluations %d steps, %.1f s); eval return %.3f; "
                 "outputs in %s", s.step, s.wall_seconds, metrics["train_steps_per_second"], s.eval_steps,
                 s.eval_seconds, metrics["eval_return_mean"], self.out)
        return metrics

    def _record_failure(self, exc: BaseException) -> None:
        """Log the error, then write the logs and ``status.json`` as far as the disk allows.

        A write that fails here (a full disk) is logged, not raised, so the
        original error is the one reported; files written earlier (the last
        checkpoint, the logs) are atomic and stay valid.
        """
        # run_failure lets the CLI keep this line off the console when it reports the error itself, once
        log.error("run failed at step %d: %s", self.state.step, exc, extra={"run_failure": exc})
        for write in (lambda: self.logs.write(self.loop),
                      lambda: self.status.write(self.loop, "failed", error=f"{type(exc).__name__}: {exc}")):
            try:
                write()
            except OSError as write_error:
                log.error("could not record the failure: %s (the files written before stay valid)", write_error)


def run(cfg: DictConfig, out_dir: Path) -> dict | None:
    """Train and evaluate as ``cfg`` says, writing into ``out_dir``.

    Returns the final figures (also in ``metrics.json``), or ``None`` when the run
    stopped at ``train.stop_at``.
    """
    return Run(cfg, out_dir).execute()
