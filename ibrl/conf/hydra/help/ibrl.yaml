# `ibrl --help`: Hydra's default help, listing the groups a user chooses from
# (not the internal schema/* nodes the presets start from).
app_name: ibrl
header: |
  ibrl: instance-based reinforcement learning under partial observability (NSM, WNNM, kernels).
  Powered by Hydra: compose a run from config groups (group=option), override any value (key=value).
footer: |
  Examples: ibrl agent=nsm seed=3 | ibrl -m agent=wnnm,nsm seed='range(10)' | ibrl resume=<run dir>
  Use --hydra-help to view Hydra specific help
template: |
  ${hydra.help.header}
  == Configuration groups ==
  Compose your configuration from those groups (group=option)

  ${ibrl_config_groups:}

  == Config ==
  Override anything in the config (foo.bar=value)

  $CONFIG

  ${hydra.help.footer}
