# A classic .POMDP problem (ibrl/Tiger-v0).
defaults:
  - /schema/env/pomdp@_here_
  - _self_
id: ibrl/Tiger-v0
