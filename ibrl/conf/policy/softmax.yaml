defaults:
  - /schema/policy/softmax@_here_
  - _self_
