# @package _global_
# Windowed MFEC: agent=mfec with agent.window=2, the last two instances of the episode (the
# observation, its change since the step before, the actions) as one key, in the units of a running
# robust scale learned on the windows.  For observations that hide what a short history shows
# (POPGym's PositionOnlyCartPole: two positions give the velocities).
#   ibrl env=gym env.id=popgym:popgym-PositionOnlyCartPoleEasy-v0 agent=mfec_window arbiter=none
# In Python: make_agent("mfec", observation_space, action_space, window=2).  Two positions are the
# fewest that carry a velocity; window 3 did no better on PositionOnlyCartPoleEasy seeds 100-104
# (2 of 5 seeds >= 0.9 with either; mean 0.873 against 0.862 at 10^5 steps).  The windows' scale is
# recomputed at 2, 4, 8, ... times its warm-up and the tables re-keyed (MFECAgent's default
# scale_refresh: doubling; chosen on seeds 100-109: 10 of 10 seeds >= 0.9, against 3 of 5 frozen),
# see docs/results/continuous/README.md.
defaults:
  - /schema/agent/mfec@agent
  - override /metric: null
  - override /update: null
  - override /policy: null
  - _self_
agent:
  window: 2
