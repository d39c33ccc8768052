# @package _global_
# The Khepera paper room with the raw readings (env=khepera_continuous, a Box of 18 floats) at the
# paper's budget (experiment=khepera_paper: 10,000 training steps with the reflex, 100 greedy steps
# from each of the three starts), and the learner that reaches a start there:
#   ibrl experiment=khepera_continuous
# agent=wnnm_novelty_replay: WNNM on 4 uniform bins per reading with the novelty bonus (beta 0.5) and
# three backward sweeps of replay through each finished episode (gamma 0.8), the discrete room's best
# additions (docs/results/khepera), chosen for the continuous room on seeds 100-109.
# Results: docs/results/continuous/README.md ("The Khepera room").
defaults:
  - khepera_paper
  - override /env: khepera_continuous
  - override /agent: wnnm_novelty_replay
  - _self_
experiment:
  name: khepera_continuous
  description: WNNM on binned raw readings with novelty and replay, the Khepera paper room, 10,000 steps
