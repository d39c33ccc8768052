# @package _global_
# No preset: every group at the root config's default, every train/eval value at its schema default.
experiment:
  name: default
