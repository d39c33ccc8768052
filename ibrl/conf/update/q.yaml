defaults:
  - /schema/update/q@_here_
  - _self_
