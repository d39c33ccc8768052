"""The files a run writes, each a callback: logs, checkpoints, metrics, plots, status.

All writes are atomic (:mod:`ibrl.core.persistence`): a reader or a crash
never sees half a file.  A run directory as the ``ibrl`` command leaves it::

    config.yaml        the resolved config (written by the command before the run)
    episodes.csv       one row per training episode           (EpisodeLogs)
    evaluations.csv    one row per evaluation                 (EpisodeLogs)
    checkpoint.ckpt    everything to resume exactly           (Checkpointer)
    metrics.json       the final figures                      (MetricsFile)
    learning_curve.png, and the env's plots (paths.png)       (Plots)
    status.json        running / completed / stopped / interrupted / failed  (StatusFile)
"""

from __future__ import annotations

import logging
import time
from pathlib import Path
from typing import Any, Callable

from ibrl.experiment import checkpoint as ckpt
from ibrl.experiment.callbacks import Callback
from ibrl.experiment.evaluation import plot_env_figures
from ibrl.experiment.logs import write_csv, write_json
from ibrl.experiment.training import COMPLETED, INTERRUPTED, PAUSED, STOPPED_EARLY

log = logging.getLogger(__name__)


class EpisodeLogs(Callback):
    """``episodes.csv`` and ``evaluations.csv`` from the loop's rows, rewritten whole on each write.

    Written before every checkpoint (so a checkpoint never points past what
    the logs hold), when training stops early, and after the final evaluation.
    """

    def __init__(self, out_dir):
        self.out = Path(out_dir)

    def write(self, loop) -> None:
        write_csv(self.out / "episodes.csv", loop.state.episode_rows, loop.episode_fields)
        if loop.state.eval_rows:
            write_csv(self.out / "evaluations.csv", loop.state.eval_rows)

    def on_train_end(self, loop) -> None:
        if loop.outcome in (INTERRUPTED, "aborted"):
            self.write(loop)

    def on_evaluation(self, loop, evaluation) -> None:
        if evaluation.final:
            self.write(loop)


class Checkpointer(Callback):
    """``checkpoint.ckpt`` on a step cadence, a wall-time cadence, and when training stops.

    Periodic checkpoints come every ``interval`` steps (0: no step cadence)
    and at the first step once ``seconds`` of wall time (the ``clock``'s)
    passed since the last checkpoint or the start of training (0: no time
    cadence), whichever comes first; the ``ibrl`` command's default is the
    time cadence alone (``train.checkpoint_seconds: 60``), as Acme's
    checkpointer does, so a run spends a bounded share of its time writing
    its memory however fast it steps.  Which steps get a checkpoint never
    changes the run: a checkpoint only reads the state.

    ``config`` is the run's resolved config (a dict, stored in the
    checkpoint); ``logs`` (an :class:`EpisodeLogs`) are written first.  When
    training ends the checkpoint is written while a cut episode is still
    open, so extending the run later continues it like an uninterrupted run;
    not after a second Ctrl-C (``aborted``: the state may be mid-step), and
    not when ``enabled`` is false.
    """

    def __init__(self, out_dir, config: dict, interval: int = 0, logs: EpisodeLogs | None = None,
                 enabled: bool = True, seconds: float = 0.0, clock: Callable[[], float] = time.monotonic):
        self.out = Path(out_dir)
        self.config = config
        self.interval = int(interval or 0)
        self.seconds = float(seconds or 0.0)
        self.logs = logs
        self.enabled = enabled
        self.clock = clock
        self._last = clock()

    @property
    def path(self) -> Path:
        return self.out / ckpt.FILENAME

    def write(self, loop) -> None:
        if not self.enabled:
            return
        if self.logs is not None:
            self.logs.write(loop)
        ckpt.save_checkpoint(self.path, config=self.config, agent=loop.agent, env=loop.env,
                             arbiter=loop.arbiter, state=loop.state)
        self._last = self.clock()

    def on_train_start(self, loop) -> None:
        self._last = self.clock()

    def on_step(self, loop) -> None:
        if not self.enabled:
            return
        if (self.interval and loop.state.step % self.interval == 0) or \
                (self.seconds and self.clock() - self._last >= self.seconds):
            loop.sync_clock()
            self.write(loop)

    def on_train_end(self, loop) -> None:
        if loop.outcome in (COMPLETED, STOPPED_EARLY, PAUSED, INTERRUPTED):
            self.write(loop)


class Plots(Callback):
    """After the final evaluation: ``learning_curve.png`` and the env's own plots (its figures hook)."""

    def __init__(self, out_dir, title: str | Callable[[], str] = "", figure_options: dict | None = None):
        self.out = Path(out_dir)
        self.title = title
        self.figure_options = figure_options

    def on_evaluation(self, loop, evaluation) -> None:
        if not evaluation.final:
            return
        from ibrl.experiment.plots import learning_curve

        title = self.title() if callable(self.title) else self.title
        learning_curve(loop.state.episode_rows, loop.state.eval_rows, self.out / "learning_curve.png", title)
        plot_env_figures(loop.eval_env, evaluation, self.out, title, self.figure_options)


class MetricsFile(Callback):
    """``metrics.json``: ``loop.metrics`` after the final evaluation (NaN as null)."""

    def __init__(self, out_dir):
        self.out = Path(out_dir)

    def on_evaluation(self, loop, evaluation) -> None:
        if evaluation.final:
            write_json(self.out / "metrics.json", loop.metrics)


class StatusFile(Callback):
    """``status.json``: what the run is doing, for ``ibrl-report`` and for resuming.

    ``running`` at the start, ``stopped`` (paused) or ``interrupted`` with
    the checkpoint step when training stops, ``completed`` after the final
    files; ``failed`` is written by the command, which sees the error.
    """

    def __init__(self, out_dir, extra: dict | None = None):
        self.out = Path(out_dir)
        self.extra = dict(extra or {})

    def write(self, loop, status: str, **fields: Any) -> None:
        write_json(self.out / "status.json", {"status": status, "step": loop.state.step, **self.extra, **fields})

    def on_train_start(self, loop) -> None:
        self.write(loop, "running")

    def on_train_end(self, loop) -> None:
        if loop.outcome == PAUSED:
            self.write(loop, "stopped", checkpoint_step=loop.state.step)
        elif loop.outcome == INTERRUPTED:
            self.write(loop, "interrupted", checkpoint_step=loop.state.step)
        elif loop.outcome == "aborted":
            self.write(loop, "interrupted", checkpoint_step=None)

    def on_evaluation(self, loop, evaluation) -> None:
        if evaluation.final:
            self.write(loop, "completed")
