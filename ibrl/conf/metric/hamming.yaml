# The fraction of equal features times action equality, with geometric decay.
_target_: ibrl.metrics.HammingMetric
