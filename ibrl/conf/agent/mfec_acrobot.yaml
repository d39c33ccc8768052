# @package _global_
# MFEC at the exploration rate chosen for experiment=acrobot (Acrobot-v1, each action held 4 env steps):
# epsilon 0.1 (MFECAgent's default is 0.05, chosen on CartPole), k 21.  Chosen on seeds 110-129 among 15
# settings (-123.1 +- 11.3 against -132.3 at epsilon 0.05), see docs/results/continuous/README.md.
#   ibrl experiment=acrobot                       # this agent
#   ibrl experiment=acrobot agent=kernel          # another agent on the same task
defaults:
  - mfec
  - _self_
agent:
  epsilon: 0.1
