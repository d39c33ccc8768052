# A classic .POMDP problem (ibrl/Shuttle-v0).
defaults:
  - /schema/env/pomdp@_here_
  - _self_
id: ibrl/Shuttle-v0
