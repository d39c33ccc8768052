# The highway's reflex: brake (or change lane) when a collision is imminent in the ego lane.
# The learner records the executed action and gets reflex_penalty instead of the reward.
defaults:
  - /schema/arbiter/arbiter@_here_
  - /schema/layer/highway_reflex@layers.reflex
  - _self_
reflex_penalty: -1.0
