# @package _global_
# Ribeiro & Hemerly (1999): 10,000 training steps at P(random) = 0.1 with the reflex on, then 100
# greedy steps from each of the three evaluation starts.  A bare `ibrl` runs the same settings
# (env=khepera brings the reflex arbiter, its penalty and the 100-step evaluation from the starts;
# the train/eval defaults are the paper's); this preset names the experiment and pins them.
#
# Choices the paper leaves open, measured on seeds 100-104 (docs/results/khepera/README.md), are in
# arbiter/reflex.yaml (the penalty -0.25 and penalise_proposal) and env/khepera.yaml (100-step
# training episodes from random collision-free poses).
# NSM keeps McCallum's reward equality (metric.match_reward=true); the reward is a continuous
# light reading here, so try `agent=nsm metric.match_reward=false` too (see the results README).
defaults:
  - override /env: khepera
  - override /agent: wnnm
  - _self_
experiment:
  name: khepera_paper
  description: WNNM in the Khepera light room, 10,000 steps, greedy from three starts
arbiter:
  reflex_penalty: -0.25
  penalise_proposal: true
train:
  steps: 10000
  eval_interval: 1000
  checkpoint_interval: 0
  checkpoint_seconds: 60
eval:
  greedy: true
  use_starts: true
