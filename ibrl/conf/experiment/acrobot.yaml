# @package _global_
# gymnasium's Acrobot-v1: swing the tip of a two-link pendulum above the bar, -1 a step, cut at 500 steps:
#   ibrl experiment=acrobot                        # MFEC (agent=mfec_acrobot), each action held for 4 env steps
#   ibrl experiment=acrobot agent=random           # any other agent on the same task
# Each action is played for 4 env steps (env.action_repeat=4, the frame skip of DQN and MFEC), so the
# 5,000 training steps (decisions) are at most 20,000 env steps; the 500-step cut still counts env steps
# and a return is the same sum of rewards as without the repeat.  Why: a greedy MFEC policy that decides
# every step can chatter between the two torques and hang still; a held decision pumps energy.  MFEC at
# epsilon 0.1 with k 21 (agent=mfec_acrobot), chosen on seeds 110-129 among 15 settings (-123.1 +- 11.3); on seeds 0-9
# -114.9 +- 13.4, every seed swings up.  Results: docs/results/continuous/README.md ("Acrobot-v1: a
# decision held for four steps").
defaults:
  - override /env: gym
  - override /agent: mfec_acrobot
  - override /arbiter: none
  - _self_
experiment:
  name: acrobot
  description: gymnasium Acrobot-v1, MFEC with each action held 4 env steps, 20,000 env steps
env:
  id: Acrobot-v1
  action_repeat: 4
train:
  steps: 5000
  eval_interval: 1250
