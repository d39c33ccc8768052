defaults:
  - /schema/update/wnnm@_here_
  - _self_
