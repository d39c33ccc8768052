# A classic .POMDP problem (ibrl/CheeseMaze-v0).
defaults:
  - /schema/env/pomdp@_here_
  - _self_
id: ibrl/CheeseMaze-v0
