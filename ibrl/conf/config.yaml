# The root config: `ibrl` with no arguments runs the Khepera paper experiment with WNNM.
defaults:
  - base_config
  - env: khepera
  - metric: wnnm
  - update: wnnm
  - policy: epsilon_greedy
  - agent: wnnm
  - arbiter: none
  - experiment: khepera_paper
  - override hydra/help: ibrl
  - _self_

seed: 0

hydra:
  job:
    name: ibrl
