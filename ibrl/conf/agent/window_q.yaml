# @package _global_
# Tabular Q-learning keyed on the last k (action, observation) pairs: a fixed history window.
defaults:
  - /schema/agent/window_q@agent
  - override /metric: null
  - override /update: null
  - override /policy: null
  - _self_
agent:
  k: 1
