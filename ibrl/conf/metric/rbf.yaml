# A Gaussian kernel on the features times action equality, with geometric decay.
_target_: ibrl.metrics.RBFMetric
