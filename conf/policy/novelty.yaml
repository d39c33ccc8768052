defaults:
  - /schema/policy/novelty@_here_
  - _self_
