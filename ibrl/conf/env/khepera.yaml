# The Khepera light room (ibrl/KheperaLight-v0): discrete observations, the paper's 1,572,864 states.
defaults:
  - /schema/env/khepera@_here_
  - _self_
obs_mode: discrete
