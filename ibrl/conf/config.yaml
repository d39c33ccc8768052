# The root config: `ibrl` with no arguments runs the Khepera paper experiment with WNNM.
# The arbiter comes before env so that an env can bring its own (env=khepera brings the reflex).
defaults:
  - base_config
  - arbiter: none
  - env: khepera
  - metric: wnnm
  - update: wnnm
  - policy: epsilon_greedy
  - agent: wnnm
  - experiment: khepera_paper
  - override hydra/help: ibrl
  - _self_

seed: 0

hydra:
  job:
    name: ibrl
