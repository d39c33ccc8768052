# @package _global_
# WNNM (weighted match, global pool of K = 8, eq. 2) with a novelty bonus (beta 0.5), three sweeps of backward replay per episode (gamma 0.8), Box features in 4 bins.
# Generated from PRESETS['wnnm_novelty_replay'] in ibrl/agents/presets.py by `python -m ibrl.experiment.schema`;
# edit the preset there, not this file.
defaults:
  - /schema/agent/instance@agent
  - /selector: top_k
  - /estimator: weighted_mean
  - override /metric: wnnm
  - override /update: wnnm_replay
  - override /policy: novelty
  - _self_
agent:
  obs_bins: 4
  selector: {k: 8, pool: global}
update: {sweeps: 3, gamma: 0.8}
policy: {beta: 0.5}
