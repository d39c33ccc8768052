# @package _global_
# The Khepera light room (ibrl/KheperaLight-v0): discrete observations, the paper's 1,572,864 states.
# The env brings its own defaults: the reflex obstacle avoidance above the learner, evaluation
# episodes of 100 greedy steps from the room's starts, and its figures' reach radius.
defaults:
  - /schema/env/khepera@env
  - override /arbiter: reflex
  - _self_
env:
  obs_mode: discrete
eval:
  max_steps: 100
  figures:
    reach_radius_mm: 150.0
