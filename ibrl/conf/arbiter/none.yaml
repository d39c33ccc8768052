# No layers above the learner: its proposal is always executed.
defaults:
  - /schema/arbiter/arbiter@_here_
  - _self_
layers: {}
