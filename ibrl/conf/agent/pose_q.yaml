# @package _global_
# PRIVILEGED ORACLE, not a partial-observability learner: tabular Q-learning keyed on the
# env's info["true_state"] (Khepera: pose cell + orientation; .POMDP envs: the hidden state).
# A reference for what aliasing costs; envs without info["true_state"] raise at the first step.
defaults:
  - /schema/agent/pose_q@agent
  - override /metric: null
  - override /update: null
  - override /policy: null
  - _self_
