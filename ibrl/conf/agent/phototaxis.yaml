# @package _global_
# A hand-coded light follower (the Phototaxis behaviour drives the actions; forward when it abstains).
defaults:
  - /schema/agent/behaviour@agent
  - override /metric: null
  - override /update: null
  - override /policy: null
  - _self_
agent:
  fallback_action: 0
