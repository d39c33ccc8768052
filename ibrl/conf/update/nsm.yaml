defaults:
  - /schema/update/nsm@_here_
  - _self_
