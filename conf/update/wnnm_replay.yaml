defaults:
  - /schema/update/wnnm_replay@_here_
  - _self_
