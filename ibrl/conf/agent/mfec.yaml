# @package _global_
# Model-Free Episodic Control (Blundell et al. 2016): per-action tables of the best return seen,
# k-nearest-neighbour values, LRU eviction (no metric/update/policy groups).
#   ibrl env=gym env.id=CartPole-v1 agent=mfec arbiter=none
# Its defaults are MFECAgent's signature (raw observation, k = 21; chosen on CartPole-v1 seeds
# 100-119, see docs/results/continuous/README.md).
defaults:
  - /schema/agent/mfec@agent
  - override /metric: null
  - override /update: null
  - override /policy: null
  - _self_
