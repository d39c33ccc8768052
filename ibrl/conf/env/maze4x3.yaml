# A classic .POMDP problem (ibrl/Maze4x3-v0).
defaults:
  - /schema/env/pomdp@_here_
  - _self_
id: ibrl/Maze4x3-v0
