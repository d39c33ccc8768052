# The Khepera's reflex obstacle avoidance above the learner.  When it fires the
# learner records the reflex's action and gets reflex_penalty instead of the reward.
# Tune with e.g. arbiter.layers.reflex.side_threshold=800 arbiter.reflex_penalty=-2
defaults:
  - /schema/arbiter/arbiter@_here_
  - /schema/layer/reflex@layers.reflex
  - _self_
reflex_penalty: -1.0
