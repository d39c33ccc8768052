# @package _global_
# A POPGym task (env=popgym; pick one with env.task=<Task>, default RepeatPreviousEasy):
#   ibrl experiment=popgym env.task=RepeatFirstEasy agent=nsm
# No arbiter. 10^5 training steps (the budget of docs/results/popgym), a greedy evaluation of 10
# episodes every 5,000 steps and at the end: a POPGym episode is 50-200 steps, so evaluation costs
# ~10% of training. metrics.json reports POPGym's normalised return (normalised_return_mean, max 1.0)
# and the fraction of evaluation episodes played perfectly (solved_fraction).
# One checkpoint, at the end (no step or time cadence): an instance agent's checkpoint holds its whole chain.
defaults:
  - override /env: popgym
  - override /agent: nsm
  - override /arbiter: none
  - _self_
experiment:
  name: popgym
  description: instance-based agents on a POPGym task
train:
  steps: 100000
  eval_interval: 5000
  checkpoint_interval: 0
  checkpoint_seconds: 0
  log_interval: 10000
eval:
  episodes: 10
  greedy: true
  max_steps: null
  use_starts: false
