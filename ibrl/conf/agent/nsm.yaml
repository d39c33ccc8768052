# @package _global_
# McCallum (1995) NSM: match length, per-action pools of K = 8, plain mean, NSM update.
defaults:
  - /schema/agent/instance@agent
  - override /metric: nsm
  - override /update: nsm
  - _self_
agent:
  selector: {k: 8, pool: per_action}
  estimator: {_target_: ibrl.agents.UniformMean}
