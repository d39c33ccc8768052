# @package _global_
# Memoryless tabular Q-learning on the current observation (no metric/update/policy groups).
defaults:
  - /schema/agent/tabular_q@agent
  - override /metric: null
  - override /update: null
  - override /policy: null
  - _self_
