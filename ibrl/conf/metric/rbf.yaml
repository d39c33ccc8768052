defaults:
  - /schema/metric/rbf@_here_
  - _self_
