# Ribeiro & Hemerly (1999). Seed paper: global similarity weighs twice local similarity.
_target_: ibrl.metrics.WNNMMetric
base_weight: 1.0
local_weight: 0.5
