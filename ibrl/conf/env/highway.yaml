# highway-env (highway-fast-v0) through ibrl's discrete adapter, ibrl/Highway-v0:
# observation [lane, speed, ttc left, ttc ego, ttc right]; use with arbiter=highway_reflex.
defaults:
  - /schema/env/highway@_here_
  - _self_
