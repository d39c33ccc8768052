defaults:
  - /schema/metric/hamming@_here_
  - _self_
