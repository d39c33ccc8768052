defaults:
  - /schema/update/wnnm_lambda@_here_
  - _self_
