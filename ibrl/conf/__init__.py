"""ibrl's Hydra configs (shipped as the package ``ibrl.conf``).

Importing this package stores the structured-config schemas and the
entry-point plugin nodes in Hydra's ConfigStore, so
``hydra.initialize_config_module("ibrl.conf")`` composes exactly what the
``ibrl`` command does.
"""

from ibrl.experiment.app import register as _register

_register()
