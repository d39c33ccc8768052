"""ibrl's core: the instance chain, the protocols, the arbiter, encoders, the registry.

Depends on numpy only.
"""

from ibrl.core.arbiter import LEARNER, Arbiter, Decision
from ibrl.core.chain import Instance, InstanceChain
from ibrl.core.check import CheckError, MetricCheckError, check_metric, metric_checks, parametrize_with_checks
from ibrl.core.check_agents import check_agent
from ibrl.core.check_rules import check_policy, check_update_rule
from ibrl.core.encoders import Encoder, global_features_of, make_encoder, mark_global_features
from ibrl.core.errors import (
    ChainFormatError,
    ConfigError,
    IbrlError,
    InvalidActionError,
    InvalidInstanceError,
    MetricStateError,
    ObservationError,
    PluginLoadError,
    ResetNeeded,
    StaleRolloutError,
    UnknownNameError,
)
from ibrl.core.evaluation import EnvFigures, EvalEpisode, env_figures_for, register_env_figures
from ibrl.core.params import Params
from ibrl.core.persistence import load_chain, save_chain
from ibrl.core.protocols import (
    Agent,
    Behaviour,
    Bindable,
    ChainChecking,
    Estimator,
    MemoryAccounting,
    Metric,
    Neighbourhood,
    NeighbourhoodDiagnosing,
    Policy,
    PolicyContext,
    Selector,
    SuppressedLearner,
    TopKCapable,
    TopKRequesting,
    UpdateRule,
    Validating,
)
from ibrl.core.registry import (
    AGENTS,
    BEHAVIOURS,
    ENVS,
    ESTIMATORS,
    METRICS,
    POLICIES,
    REGISTRIES,
    SELECTORS,
    UPDATES,
    Registry,
)

__all__ = [
    "AGENTS", "BEHAVIOURS", "ENVS", "ESTIMATORS", "METRICS", "POLICIES", "REGISTRIES", "SELECTORS", "UPDATES", "LEARNER",
    "Agent", "Arbiter", "Behaviour", "ChainFormatError", "ConfigError", "Decision", "Encoder", "Estimator",
    "IbrlError", "Instance", "InstanceChain", "InvalidInstanceError", "Metric", "MetricCheckError",
    "MetricStateError", "Neighbourhood", "ObservationError", "Params", "PluginLoadError", "Policy", "PolicyContext",
    "Registry", "Selector", "StaleRolloutError", "UnknownNameError", "UpdateRule", "InvalidActionError", "ResetNeeded",
    "EnvFigures", "EvalEpisode", "env_figures_for", "register_env_figures",
    "check_metric", "global_features_of", "load_chain", "save_chain", "make_encoder", "mark_global_features", "metric_checks",
    "parametrize_with_checks", "CheckError", "check_agent", "check_policy", "check_update_rule",
    "Bindable", "ChainChecking", "MemoryAccounting", "NeighbourhoodDiagnosing", "SuppressedLearner", "TopKCapable",
    "TopKRequesting", "Validating",
]
