# A classic .POMDP problem (ibrl/McCallumMaze-v0).
defaults:
  - /schema/env/pomdp@_here_
  - _self_
id: ibrl/McCallumMaze-v0
