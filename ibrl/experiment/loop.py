"""Old import path of the run loop, kept for scripts: the loop now lives in one module per idea.

:mod:`~ibrl.experiment.training` (the loop), :mod:`~ibrl.experiment.episode`
(the shared step), :mod:`~ibrl.experiment.evaluation`,
:mod:`~ibrl.experiment.callbacks` and :mod:`~ibrl.experiment.outputs`
(what a run writes), :mod:`~ibrl.experiment.settings`,
:mod:`~ibrl.experiment.signals`, :mod:`~ibrl.experiment.run` (a run from a config).
"""

from ibrl.experiment.errors import Interrupted, RunError
from ibrl.experiment.run import Run, run
from ibrl.experiment.settings import check_run_settings
from ibrl.experiment.training import TIMING_KEYS, RunState

__all__ = ["Interrupted", "RunError", "Run", "RunState", "TIMING_KEYS", "check_run_settings", "run"]
