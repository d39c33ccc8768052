# The Khepera light room with raw sensor readings (Box of 18 floats): use a kernel metric.
defaults:
  - /schema/env/khepera@_here_
  - _self_
obs_mode: continuous
