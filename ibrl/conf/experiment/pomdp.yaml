# @package _global_
# A classic POMDP benchmark: no arbiter; greedy evaluation over 20 episodes.
defaults:
  - override /env: tiger
  - override /agent: nsm
  - override /arbiter: none
  - _self_
experiment:
  name: pomdp
  description: instance-based agents on a classic .POMDP problem
train:
  steps: 20000
  eval_interval: 2000
  checkpoint_interval: 5000
eval:
  episodes: 20
  greedy: true
  max_steps: null
