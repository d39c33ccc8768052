# @package _global_
# A kernel agent: RBF history kernel, global pool of K = 8, weighted mean, eq. 2 update.
# Generated from PRESETS['kernel'] in ibrl/agents/presets.py by `python -m ibrl.experiment.schema`;
# edit the preset there, not this file.
defaults:
  - /schema/agent/instance@agent
  - override /metric: rbf
  - override /update: wnnm
  - _self_
agent:
  selector: {k: 8, pool: global}
  estimator: {_target_: ibrl.agents.WeightedMean}
