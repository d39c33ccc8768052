"""Structured configs: the schema of every config group, registered in Hydra's ConfigStore.

Each YAML preset under ``ibrl/conf/<group>/`` starts from one of these schemas
(``defaults: [/schema/<group>/<name>@_here_, _self_]``), so a typo
(``metric.locl_weight=1``) or a wrong type (``train.steps=many``) fails at
composition time with Hydra's message naming the key.  The dataclasses
mirror the constructors' signatures and defaults; ``tests/test_app_compose``
checks that they stay in sync.

Objects are built from ``_target_`` by :func:`hydra.utils.instantiate`
(see :mod:`ibrl.experiment.build`); the agent's spaces and seed are passed
at instantiate time.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Dict, List, Optional

from hydra.core.config_store import ConfigStore
from omegaconf import MISSING

# --------------------------------------------------------------------- metrics


@dataclass
class NSMMetricConf:
    _target_: str = "ibrl.metrics.NSMMetric"
    match_reward: bool = True
    include_current: bool = True


@dataclass
class WNNMMetricConf:
    _target_: str = "ibrl.metrics.WNNMMetric"
    # None: the env's marked global features (region, compass on the Khepera)
    global_features: Optional[List[int]] = None
    base_weight: float = 1.0
    local_weight: float = 0.5
    match_reward: bool = False
    include_current: bool = True


@dataclass
class RBFMetricConf:
    _target_: str = "ibrl.metrics.RBFMetric"
    bandwidth: float = 1.0
    decay: float = 0.5
    match_action: bool = True
    include_current: bool = True


@dataclass
class HammingMetricConf:
    _target_: str = "ibrl.metrics.HammingMetric"
    decay: float = 0.5
    match_action: bool = True
    include_current: bool = True


# ---------------------------------------------------------------- update rules


@dataclass
class WNNMUpdateConf:
    _target_: str = "ibrl.agents.WNNMUpdate"
    alpha: float = 0.2
    gamma: float = 0.9
    weights: str = "max"  # max | sum | raw


@dataclass
class NSMUpdateConf:
    _target_: str = "ibrl.agents.NSMUpdate"
    beta: float = 0.1
    gamma: float = 0.9


@dataclass
class QUpdateConf:
    _target_: str = "ibrl.agents.QUpdate"
    alpha: float = 0.2
    gamma: float = 0.9


# -------------------------------------------------------------------- policies


@dataclass
class EpsilonGreedyConf:
    _target_: str = "ibrl.agents.EpsilonGreedy"
    epsilon: float = 0.1


@dataclass
class SoftmaxConf:
    _target_: str = "ibrl.agents.Softmax"
    temperature: float = 1.0


# ---------------------------------------------------------------------- agents


@dataclass
class TopKSelectorConf:
    _target_: str = "ibrl.agents.TopKSelector"
    k: int = 8
    pool: str = "global"  # global | per_action


@dataclass
class EstimatorConf:
    _target_: str = "ibrl.agents.WeightedMean"  # or ibrl.agents.UniformMean
    fallback: float = 0.0


@dataclass
class InstanceAgentConf:
    """An InstanceAgent; ``metric``, ``update`` and ``policy`` come from their own groups."""

    _target_: str = "ibrl.agents.InstanceAgent"
    metric: Any = "${metric}"
    selector: TopKSelectorConf = field(default_factory=TopKSelectorConf)
    estimator: EstimatorConf = field(default_factory=EstimatorConf)
    update: Any = "${update}"
    policy: Any = "${policy}"
    capacity: Optional[int] = None
    initial_q: float = 0.0


@dataclass
class TabularQConf:
    _target_: str = "ibrl.agents.TabularQ"
    alpha: float = 0.2
    gamma: float = 0.9
    epsilon: float = 0.1
    initial_q: float = 0.0


@dataclass
class WindowQConf:
    _target_: str = "ibrl.agents.WindowQ"
    k: int = 1
    alpha: float = 0.2
    gamma: float = 0.9
    epsilon: float = 0.1
    initial_q: float = 0.0


@dataclass
class RandomAgentConf:
    _target_: str = "ibrl.agents.RandomAgent"


@dataclass
class PhototaxisConf:
    """The Phototaxis behaviour (ibrl.agents.behaviours) as a layer or as an agent's driver."""

    _target_: str = "ibrl.agents.behaviours.Phototaxis"
    name: str = "phototaxis"
    front_sensors: List[int] = field(default_factory=lambda: [2, 3])
    left_sensors: List[int] = field(default_factory=lambda: [0, 1, 7])
    tolerance: float = 1.0
    dark_level: float = 499.0
    forward_action: int = 0
    right_action: int = 1
    left_action: int = 2


@dataclass
class BehaviourAgentConf:
    """A hand-coded agent: a behaviour drives the actions, ``fallback_action`` when it abstains."""

    _target_: str = "ibrl.experiment.build.BehaviourAgent"
    behaviour: PhototaxisConf = field(default_factory=PhototaxisConf)
    fallback_action: int = 0


# ------------------------------------------------------------- arbiter layers


@dataclass
class ReflexAvoidanceConf:
    _target_: str = "ibrl.agents.behaviours.ReflexAvoidance"
    # one number for all front sensors, or one per sensor
    threshold: Any = field(default_factory=lambda: [450.0, 60.0, 60.0, 450.0])
    front_sensors: List[int] = field(default_factory=lambda: [1, 2, 3, 4])
    left_sensors: List[int] = field(default_factory=lambda: [0, 1, 2])
    right_sensors: List[int] = field(default_factory=lambda: [3, 4, 5])
    side_threshold: Optional[float] = 900.0
    side_sensors: List[int] = field(default_factory=lambda: [0, 5])
    forward_action: int = 0
    right_action: int = 1
    left_action: int = 2
    name: str = "reflex"


@dataclass
class ArbiterConf:
    """Subsumption layers above the learner, highest priority first (a mapping keeps the order).

    When a layer acts, the learner records the executed action and, if
    ``reflex_penalty`` is not null, receives it instead of the env's reward
    for that step (the paper's strong negative reinforcement).  With
    ``penalise_proposal`` the proposal the layer replaced (when it differs
    from the executed action) is also moved towards ``reflex_penalty``, as
    if it had ended the episode there: otherwise a forward step the reflex
    always vetoes is never valued at all.
    """

    layers: Dict[str, Any] = field(default_factory=dict)
    reflex_penalty: Optional[float] = -1.0
    # Also credit the learner's vetoed proposal with reflex_penalty (agent.learn_from_suppressed),
    # when the layer executed a different action; off in the paper.
    penalise_proposal: bool = False


# ------------------------------------------------------------------------ envs


@dataclass
class GymEnvConf:
    """Any gymnasium id; extra constructor kwargs with ``+env.<name>=<value>``."""

    _target_: str = "ibrl.experiment.build.make_env"
    id: str = MISSING
    max_episode_steps: Optional[int] = None


@dataclass
class KheperaLayoutConf:
    """The room (:class:`ibrl.envs.khepera.layout.RoomLayout`), mm; the defaults are ``default_layout()``.

    ``env.layout.light=[290,300]`` or ``env.layout.width=0`` are checked when the env is built: a
    degenerate room, a light inside a box or a start overlapping one raises ``ConfigError`` naming it.
    """

    width: float = 1000.0
    height: float = 600.0
    boxes: List[Any] = field(default_factory=lambda: [
        [250.0, 150.0, 330.0, 450.0], [480.0, 400.0, 600.0, 600.0], [520.0, 0.0, 600.0, 220.0],
        [720.0, 250.0, 800.0, 330.0]])  # (x_min, y_min, x_max, y_max) each
    light: List[float] = field(default_factory=lambda: [880.0, 480.0])
    starts: List[Any] = field(default_factory=lambda: [[80.0, 80.0, 0], [80.0, 520.0, 0], [130.0, 270.0, 2]])
    region_x_splits: Optional[List[float]] = None  # None: three equal columns
    region_y_splits: Optional[List[float]] = None  # None: two equal rows


@dataclass
class KheperaEnvConf:
    _target_: str = "ibrl.experiment.build.make_env"
    id: str = "ibrl/KheperaLight-v0"
    layout: KheperaLayoutConf = field(default_factory=KheperaLayoutConf)
    obs_mode: str = "discrete"  # discrete | continuous
    max_episode_steps: int = 100  # training restarts from a random pose every 100 steps
    sensor_noise: float = 0.0
    motor_noise: float = 0.0
    light_falloff: float = 300.0
    light_cuts: List[float] = field(default_factory=lambda: [0.1, 0.25, 0.5])
    proximity_cuts: List[float] = field(default_factory=lambda: [1.0, 100.0, 400.0])
    substeps: int = 3


@dataclass
class POMDPEnvConf:
    """A .POMDP problem: ``id`` one of the shipped ones, or ``ibrl/POMDP-v0`` with ``path``."""

    _target_: str = "ibrl.experiment.build.make_env"
    id: str = "ibrl/Tiger-v0"
    path: Optional[str] = None
    max_episode_steps: Optional[int] = None  # None: the problem's default
    reset_observation: Optional[str] = None  # mean | uniform | an action; None: the problem's default


@dataclass
class HighwayEnvConf:
    """highway-env's highway-fast-v0 with a 5-feature discrete observation (``ibrl/Highway-v0``)."""

    _target_: str = "ibrl.experiment.build.make_env"
    id: str = "ibrl/Highway-v0"
    duration: int = 30
    lanes_count: int = 3
    vehicles_count: int = 20
    ttc_horizon: int = 10
    ttc_thresholds: List[float] = field(default_factory=lambda: [3.0, 6.0])
    config: Optional[Dict[str, Any]] = None  # raw highway-env config entries
    max_episode_steps: Optional[int] = None  # a TimeLimit on top of ``duration``


@dataclass
class HighwayReflexConf:
    _target_: str = "ibrl.agents.highway_reflex.HighwayReflex"
    name: str = "reflex"
    imminent_bucket: int = 0
    prefer: str = "slower"  # slower | lane_change
    safe_bucket: int = 2
    lanes_count: Optional[int] = None
    left_action: int = 0
    right_action: int = 2
    slower_action: int = 4


# --------------------------------------------------------------- run settings


@dataclass
class TrainConf:
    steps: int = 10_000
    eval_interval: int = 1_000  # greedy evaluation every N steps; 0: only at the end
    eval_episodes: Optional[int] = None  # periodic eval episodes; None: as eval.episodes
    checkpoint_interval: int = 1_000  # 0: only at the end (and on Ctrl-C)
    progress: bool = True  # tqdm bar (only on a terminal)
    log_interval: int = 1_000  # a log line every N steps; 0: none
    stop_at: Optional[int] = None  # checkpoint and stop at this step (resume later)


@dataclass
class EvalConf:
    episodes: int = 10  # ignored when the env has evaluation starts and use_starts
    greedy: bool = True
    max_steps: Optional[int] = None  # cap per evaluation episode; None: the env's horizon
    use_starts: bool = True  # one episode per env.unwrapped.evaluation_starts, if any
    seed_offset: int = 1_000_000  # evaluation episode k resets with seed + seed_offset + k
    reach_radius_mm: float = 150.0  # Khepera: a start "reaches" the light within this radius


@dataclass
class OutputConf:
    plots: bool = True
    checkpoint: bool = True


@dataclass
class ExperimentConf:
    name: str = "custom"
    description: str = ""


@dataclass
class Config:
    env: Any = MISSING
    agent: Any = MISSING
    metric: Any = None
    update: Any = None
    policy: Any = None
    arbiter: ArbiterConf = field(default_factory=ArbiterConf)
    experiment: ExperimentConf = field(default_factory=ExperimentConf)
    seed: int = 0
    train: TrainConf = field(default_factory=TrainConf)
    eval: EvalConf = field(default_factory=EvalConf)
    output: OutputConf = field(default_factory=OutputConf)
    resume: Optional[str] = None  # a run directory holding checkpoint.ckpt


SCHEMAS: dict[str, dict[str, type]] = {
    "metric": {"nsm": NSMMetricConf, "wnnm": WNNMMetricConf, "rbf": RBFMetricConf, "hamming": HammingMetricConf},
    "update": {"wnnm": WNNMUpdateConf, "nsm": NSMUpdateConf, "q": QUpdateConf},
    "policy": {"epsilon_greedy": EpsilonGreedyConf, "softmax": SoftmaxConf},
    "agent": {
        "instance": InstanceAgentConf,
        "tabular_q": TabularQConf,
        "window_q": WindowQConf,
        "random": RandomAgentConf,
        "behaviour": BehaviourAgentConf,
    },
    "arbiter": {"arbiter": ArbiterConf},
    "env": {"gym": GymEnvConf, "khepera": KheperaEnvConf, "pomdp": POMDPEnvConf, "highway": HighwayEnvConf},
    "layer": {"reflex": ReflexAvoidanceConf, "phototaxis": PhototaxisConf, "highway_reflex": HighwayReflexConf},
    "experiment": {"experiment": ExperimentConf},
}

_registered = False


def register_configs() -> None:
    """Store the schemas (group ``schema/<group>``) and the root ``base_config`` (idempotent)."""
    global _registered
    if _registered:
        return
    cs = ConfigStore.instance()
    cs.store(name="base_config", node=Config)
    for group, nodes in SCHEMAS.items():
        for name, node in nodes.items():
            cs.store(group=f"schema/{group}", name=name, node=node)
    _registered = True
