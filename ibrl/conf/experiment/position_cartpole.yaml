# @package _global_
# POPGym's PositionOnlyCartPoleEasy (pip install popgym): CartPole showing the cart position and the
# pole angle only, 1/200 a step for at most 200 steps (the return is normalised, 1.0 at best):
#   ibrl experiment=position_cartpole                  # windowed MFEC (agent=mfec_window)
#   ibrl experiment=position_cartpole agent=window_kernel
# No arbiter, 10^5 training steps (the issue's budget), a greedy evaluation of 10 episodes every
# 25,000 steps.  Results: docs/results/continuous/README.md ("Memory"): windowed MFEC with its
# refreshed units, 10 of 10 seeds >= 0.9 at 10^5 steps (0.986 on seeds 0-9).
defaults:
  - override /env: gym
  - override /agent: mfec_window
  - override /arbiter: none
  - _self_
experiment:
  name: position_cartpole
  description: POPGym PositionOnlyCartPoleEasy (the velocities hidden), 10^5 steps
env:
  id: popgym:popgym-PositionOnlyCartPoleEasy-v0
train:
  steps: 100000
  eval_interval: 25000
