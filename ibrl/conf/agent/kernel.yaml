# @package _global_
# A kernel agent: compact RBF kernel on features in a refreshed running robust scale, per-action pools of K = 21, weighted mean with an optimistic fallback, Monte-Carlo returns along the chain.
# Generated from PRESETS['kernel'] in ibrl/agents/presets.py by `python -m ibrl.experiment.schema`;
# edit the preset there, not this file.
defaults:
  - /schema/agent/instance@agent
  - /selector: top_k
  - /estimator: weighted_mean
  - override /metric: window_rbf
  - override /update: mc
  - _self_
agent:
  selector: {k: 21, pool: per_action}
  estimator: {fallback: 100.0}
metric: {window: 1, bandwidth: 0.5, shrink: 0.25, scale_refresh: doubling}
