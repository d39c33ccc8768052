# McCallum (1995): the match length (every field of the constructor can be set: metric.match_reward=false).
_target_: ibrl.metrics.NSMMetric
