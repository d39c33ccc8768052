"""Named agent presets: the classic compositions of an ``InstanceAgent``, declared once.

:data:`PRESETS` is the single source of the presets.  ``make_agent(name,
observation_space, action_space, seed, **overrides)`` builds one from it, and
the command line's ``ibrl/conf/agent/<name>.yaml`` files are generated from
it (``python -m ibrl.experiment.schema`` rewrites them; a test fails when
one differs from what the preset says, or when an InstanceAgent preset
exists in YAML only).

Each box is named by its registry name (:mod:`ibrl.core.registry`), which is
also its config-group option on the command line: ``metric``, ``update``,
``policy``, ``selector`` and ``estimator``.  Overrides are grouped by box:
``metric={...}``, ``selector={...}``, ``estimator={...}``, ``update={...}``,
``policy={...}``, plus the agent's own ``capacity`` and ``initial_q``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import ibrl.metrics  # noqa: F401  (registers the metrics; importing ibrl.agents registers the rest)
from ibrl.agents.instance import InstanceAgent
from ibrl.core.errors import ConfigError
from ibrl.core.registry import ESTIMATORS, METRICS, POLICIES, SELECTORS, UPDATES

#: the boxes of an InstanceAgent, each with the registry that names its options
BOXES = {"metric": METRICS, "selector": SELECTORS, "estimator": ESTIMATORS, "update": UPDATES, "policy": POLICIES}


@dataclass(frozen=True)
class Preset:
    """One InstanceAgent composition: a registry name per box, and the parameters a preset sets."""

    description: str
    metric: str
    update: str
    selector: str = "top_k"
    estimator: str = "weighted_mean"
    policy: str = "epsilon_greedy"
    #: the selector's parameters (``k``, ``pool``)
    selector_params: dict = field(default_factory=dict)
    #: the estimator's parameters (e.g. an optimistic ``fallback``)
    estimator_params: dict = field(default_factory=dict)
    #: the InstanceAgent's own parameters (e.g. ``obs_scale``)
    agent: dict = field(default_factory=dict)
    #: the metric's parameters (e.g. what a hard match compares)
    metric_params: dict = field(default_factory=dict)
    #: the update rule's parameters (e.g. replay sweeps)
    update_params: dict = field(default_factory=dict)
    #: the policy's parameters (e.g. a novelty bonus's beta)
    policy_params: dict = field(default_factory=dict)

    def params(self, box: str) -> dict:
        """The parameters this preset gives ``box`` (empty: the registered class's defaults)."""
        return dict(getattr(self, f"{box}_params", {}))


PRESETS: dict[str, Preset] = {
    "nsm": Preset("McCallum (1995) NSM: match length, per-action pools of K = 8, plain mean, NSM update.",
                  metric="nsm", update="nsm", selector_params={"k": 8, "pool": "per_action"},
                  estimator="uniform_mean"),
    "wnnm": Preset("Ribeiro & Hemerly (1999): weighted match, global pool of K = 8, weighted mean, eq. 2 update.",
                   metric="wnnm", update="wnnm", selector_params={"k": 8, "pool": "global"}),
    # The rbf kernel (one instance, the action that led into it matched exactly, reach 1.5 bandwidths
    # shrinking as t^-1/4) on features in the units of a running robust scale that follows the stream:
    # metric window_rbf with a window of one instance, its scale recomputed at 2, 4, 8, ... times its
    # 500-row warm-up and every stored point mapped again (scale_refresh "doubling").  A scale frozen
    # after the warm-up (obs_scale "robust", this preset before) is learned on the first, short
    # episodes of near-random play and weighs what later episodes spread over (CartPole's cart
    # position) far above the rest: on CartPole-v1 seeds 100-104 the refreshed units gave 315.9
    # against 178.0 frozen (docs/results/continuous).
    # Episodic control on the chain: each instance's value is the Monte-Carlo return that followed it
    # (update "mc", gamma 0.99), read through per-action pools of K = 21 (the neighbours that took
    # the action); an action without a neighbour within reach is valued optimistically (fallback 100
    # = 1 / (1 - gamma) for rewards <= 1), so new regions get tried.  K, the bandwidth and the update
    # were chosen on CartPole-v1 seeds 100-101, the units on seeds 100-109 (docs/results/continuous).
    "kernel": Preset("A kernel agent: compact RBF kernel on features in a refreshed running robust scale, "
                     "per-action pools of K = 21, weighted mean with an optimistic fallback, Monte-Carlo returns "
                     "along the chain.",
                     metric="window_rbf", update="mc", selector_params={"k": 21, "pool": "per_action"},
                     estimator_params={"fallback": 100.0},
                     metric_params={"window": 1, "bandwidth": 0.5, "shrink": 0.25, "scale_refresh": "doubling"}),
    # The same with a window of the last instances as one point (metric window_rbf, running units of
    # its own), for observations that hide part of the state.
    "window_kernel": Preset("The kernel agent over windows: a compact Gaussian kernel on the last `window` instances "
                            "(window_rbf), per-action pools of K = 21, Monte-Carlo returns along the chain.",
                            metric="window_rbf", update="mc", selector_params={"k": 21, "pool": "per_action"},
                            estimator_params={"fallback": 100.0}),
    # NSM whose match compares observations only: where the answer is an observation a fixed lag back
    # (POPGym's RepeatPrevious), matching actions and rewards too multiplies the histories to tell apart
    # (docs/results/popgym/README.md); where the actions carry the memory (RepeatFirst) it cannot work.
    "nsm_obs": Preset("NSM matching observations only (match_action and match_reward off): per-action pools of "
                      "K = 8, plain mean, NSM update.",
                      metric="nsm", update="nsm", selector_params={"k": 8, "pool": "per_action"},
                      estimator="uniform_mean", metric_params={"match_action": False, "match_reward": False}),
    # WNNM with the discrete Khepera room's best additions (docs/results/khepera): a novelty bonus
    # beta / sqrt(1 + n(a)) in training and three backward sweeps of replay through each finished
    # episode (gamma 0.8).  Box features are cut into 4 uniform bins (obs_bins; ignored on discrete
    # spaces, so on env=khepera this is the discrete page's learner exactly).  On the continuous room
    # (experiment=khepera_continuous) chosen on seeds 100-109: 7 of 10 seeds reach a start, as with
    # novelty alone, but with more starts (1.2 against 0.7) and closer (268 against 350 mm)
    # (docs/results/continuous).
    "wnnm_novelty_replay": Preset("WNNM (weighted match, global pool of K = 8, eq. 2) with a novelty bonus (beta 0.5), "
                                  "three sweeps of backward replay per episode (gamma 0.8), Box features in 4 bins.",
                                  metric="wnnm", update="wnnm_replay", policy="novelty",
                                  selector_params={"k": 8, "pool": "global"}, agent={"obs_bins": 4},
                                  update_params={"sweeps": 3, "gamma": 0.8}, policy_params={"beta": 0.5}),
}


def build_preset(name: str, observation_space: Any, action_space: Any, seed: int | None = None,
                 **overrides) -> InstanceAgent:
    """The preset ``name`` as an InstanceAgent; ``overrides`` as in the module docstring.

    ``global_features=[...]`` is short for ``metric={"global_features": [...]}``
    (wnnm's indices of the features that must match exactly; needed on an
    env that does not mark them).  Raises ConfigError if both are given, and
    at construction if neither is given where the metric needs them.
    """
    if "global_features" in overrides:
        glob = overrides.pop("global_features")
        metric = dict(overrides.pop("metric", {}))
        if "global_features" in metric:
            raise ConfigError(f"{name}: global_features given twice (as global_features= and in metric=); pass one")
        overrides["metric"] = {**metric, "global_features": glob}
    preset = PRESETS[name]
    parts = {box: registry.get(getattr(preset, box))(**{**preset.params(box), **overrides.pop(box, {})})
             for box, registry in BOXES.items()}
    return InstanceAgent(observation_space, action_space, seed=seed, **parts, **{**preset.agent, **overrides})


def preset_agent(name: str):
    """The factory ``(observation_space, action_space, seed=None, **overrides)`` of the preset ``name``.

    What :data:`~ibrl.core.registry.AGENTS` registers under the preset's
    name (``make_agent("nsm", ...)``), one per entry of :data:`PRESETS`.
    """
    if name not in PRESETS:
        raise ConfigError(f"no agent preset {name!r}; presets: {', '.join(PRESETS)}")

    def factory(observation_space: Any, action_space: Any, seed: int | None = None, **overrides) -> InstanceAgent:
        return build_preset(name, observation_space, action_space, seed, **overrides)

    factory.__name__ = factory.__qualname__ = f"{name}_agent"
    factory.__doc__ = f"The {name!r} preset of PRESETS: {PRESETS[name].description}"
    return factory


#: preset name -> its factory (registered as agents by :mod:`ibrl.agents`)
PRESET_AGENTS = {name: preset_agent(name) for name in PRESETS}

#: McCallum's NSM, Ribeiro & Hemerly's WNNM and the RBF kernel agent, as functions
nsm_agent, wnnm_agent, kernel_agent = PRESET_AGENTS["nsm"], PRESET_AGENTS["wnnm"], PRESET_AGENTS["kernel"]
nsm_obs_agent, window_kernel_agent = PRESET_AGENTS["nsm_obs"], PRESET_AGENTS["window_kernel"]
wnnm_novelty_replay_agent = PRESET_AGENTS["wnnm_novelty_replay"]
