defaults:
  - /schema/metric/wnnm@_here_
  - _self_
# Seed paper: global similarity weighs twice local similarity.
base_weight: 1.0
local_weight: 0.5
