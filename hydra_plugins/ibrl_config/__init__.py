"""A Hydra search-path plugin shipped with ibrl (Hydra finds it in the ``hydra_plugins`` namespace).

When Hydra builds the config search path for ibrl's own configs
(``pkg://ibrl.conf``), it registers ibrl's generated config nodes
(:func:`ibrl.experiment.schema.register_configs`) and puts the ConfigStore
before the YAML folder, so a plain YAML part (a file with a ``_target_``) is
read through the node generated from its target's signature.  Search paths
of other Hydra apps are left alone.
"""

from hydra.core.config_search_path import ConfigSearchPath
from hydra.plugins.search_path_plugin import SearchPathPlugin

IBRL_CONF = "pkg://ibrl.conf"


class IbrlGeneratedConfigs(SearchPathPlugin):
    """ibrl's generated nodes first, for ibrl's config tree only."""

    def manipulate_search_path(self, search_path: ConfigSearchPath) -> None:
        if not any(element.path == IBRL_CONF for element in search_path.get_path()):
            return
        from ibrl.experiment.schema import register_configs

        register_configs()
        # "schema" as Hydra names its own ConfigStore entry: what it loads is taken as a schema
        # itself, not matched against a node of the same name (Hydra 1.0's deprecated matching).
        search_path.prepend("schema", "structured://", anchor="main")
