# @package _global_
# Model-Free Episodic Control (Blundell et al. 2016): per-action tables of the best return seen,
# k-nearest-neighbour values, LRU eviction (no metric/update/policy groups).
#   ibrl env=gym env.id=CartPole-v1 agent=mfec arbiter=none
# The preset's defaults differ from MFECAgent's signature in two values, chosen on CartPole-v1
# seeds 100-119 (docs/results/continuous/README.md): the embedding is the raw observation
# (obs_scale null, the paper's and issue's "observation itself"; robust scaling gave 194 vs 248
# greedy return at 20k steps on seeds 100-109) and k = 21 neighbours (266 vs 227 on seeds 100-119).
defaults:
  - /schema/agent/mfec@agent
  - override /metric: null
  - override /update: null
  - override /policy: null
  - _self_
agent:
  k: 21
  obs_scale: null
