# @package _global_
# An InstanceAgent from the metric, update and policy groups: compose freely,
#   ibrl agent=instance metric=rbf update=wnnm env=khepera_continuous
defaults:
  - /schema/agent/instance@agent
  - _self_
