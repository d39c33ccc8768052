"""The experiment layer: the Hydra app, the run loop, logs, checkpoints, plots, reports.

The only part of ibrl that knows Hydra.  One module per idea: :mod:`.training` (the
loop behind both ``ibrl.train`` and the command), :mod:`.episode` (the step training and
evaluation share), :mod:`.evaluation`, :mod:`.callbacks`, :mod:`.outputs` and
:mod:`.tensorboard` (what a run writes), :mod:`.settings`, :mod:`.signals`,
:mod:`.api` (``ibrl.train``, ``ibrl.evaluate``, ``ibrl.load_agent``, ``ibrl.load_run``),
:mod:`.run` (a run from a composed config: ``run(cfg, out_dir)``, for notebooks and
tests), :mod:`.app` (the Hydra command).
"""
