# @package _global_
# Uniformly random actions.
defaults:
  - /schema/agent/random@agent
  - override /metric: null
  - override /update: null
  - override /policy: null
  - _self_
