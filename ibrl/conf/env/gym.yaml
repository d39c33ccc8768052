# Any registered gymnasium env with a Discrete action space:
#   ibrl env=gym env.id=FrozenLake-v1 +env.is_slippery=false
defaults:
  - /schema/env/gym@_here_
  - _self_
