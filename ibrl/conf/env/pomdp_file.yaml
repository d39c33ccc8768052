# Any Cassandra .POMDP file: ibrl env=pomdp_file env.path=/path/to/problem.POMDP
defaults:
  - /schema/env/pomdp@_here_
  - _self_
id: ibrl/POMDP-v0
path: ???
