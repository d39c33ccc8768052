# @package _global_
# Ribeiro & Hemerly (1999): 10,000 training steps at P(random) = 0.1 with the reflex
# on, then 100 greedy steps from each of the three evaluation starts (env=khepera brings the
# reflex arbiter and the 100-step evaluation; this preset adds the paper's training settings).
#
# Choices the paper leaves open, measured on seeds 100-104 (docs/results/khepera/README.md):
# * the reflex penalty is -0.25, not -1: at -1 the penalties of the reflex-heavy training
#   swamp the weak light reward (0 in the shadows, <= ~0.7 by the lamp), every value in the
#   dark goes negative and the greedy robot "dances" in place (final distance ~700 mm);
# * the vetoed proposal is penalised too (arbiter.penalise_proposal): the chain records the
#   reflex's turn, so without it a forward step the reflex always vetoes is never valued;
# * training restarts from a random collision-free pose every 100 steps (the env's
#   max_episode_steps default, as long as an evaluation episode): 100 episodes, not 10 of
#   1,000 steps in which a robot stuck in a shadow taught the learner nothing about the lamp.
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
  checkpoint_interval: 1000
eval:
  greedy: true
  use_starts: true
