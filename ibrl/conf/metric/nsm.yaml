defaults:
  - /schema/metric/nsm@_here_
  - _self_
