defaults:
  - /schema/policy/epsilon_greedy@_here_
  - _self_
