"""``InstanceAgent``: chain + metric + selector + estimator + update rule + policy.

One step of the loop, after the environment answered action ``a_t``::

    chain.append(a_t, o_t, r_t)                 # the instance s_t; the chain pushes it into metric_state
    positions, d = metric_state.sparse_scores() # history match against s_t
    N_t = selector.select(chain, positions, d)  # K nearest
    Q(s_t) = estimator.estimate(chain, N_t)     # stored as Q[t, ·]
    update_state.update(N_{t-1}, a_t, r_t, Q(s_t), terminated)
    update_state.end_episode()                  # only when the episode ended
    a_{t+1} = policy.select(Q(s_t), greedy, PolicyContext(chain, N_t))

``metric_state = metric.bind(chain)`` is the metric's running state on the
agent's chain (:class:`ibrl.metrics.HistoryState`) and ``update_state``
the update rule's (:func:`~ibrl.core.protocols.bind_update`: the memory of a
rule that remembers the running episode, an
:class:`~ibrl.agents.updates_chain.EpisodeState`; for a rule without one,
the rule called with the chain), both made when the agent is built; the
parts stay their parameters, the agent owns the chain and the bound states,
and its checkpoints store them.  When the bound state is
:class:`~ibrl.core.protocols.TopKCapable` (an exact shortcut, see
:meth:`ibrl.metrics.top_k_path.HardMatchState.top_k`) and the selector
:class:`~ibrl.core.protocols.TopKRequesting`, the two middle lines are one
``metric_state.top_k(k, pool)`` call with the same result; set
``agent.use_top_k = False`` to force the two-call path.  The agent resolves
such optional capabilities of its parts once, when it is built or loaded,
not on every step.

The action recorded is the one the environment executed: when a reflex
behaviour replaced the agent's proposal, pass it as ``executed_action`` and
the agent learns from what really happened.

When ``info`` carries ``true_state`` the agent records it per instance (for
:meth:`InstanceAgent.neighbourhood_diagnostics`, aliasing analysis only; it
never acts on it).
"""

from __future__ import annotations

import copy
from typing import Any

import numpy as np

from ibrl.agents import _kernels
from ibrl.agents.base import BaseAgent
from ibrl.agents.diagnostics import TrueStateStore, neighbourhood_purity, true_state_of
from ibrl.agents.updates_chain import EpisodicUpdate
from ibrl.core.chain import InstanceChain
from ibrl.core.errors import ConfigError
from ibrl.core.protocols import (
    Bindable,
    BoundUpdate,
    ChainChecking,
    Estimator,
    MemoryAccounting,
    Metric,
    Policy,
    PolicyContext,
    Selector,
    TopKCapable,
    TopKRequesting,
    UpdateRule,
    Validating,
    bind_metric,
    bind_update,
    missing_methods,
)
from ibrl.metrics.base import HistoryMetric, HistoryState


def _check_part(name: str, part: Any, protocol: type) -> None:
    """ConfigError unless ``part`` has the methods of ``protocol``; then its ``validate()``, if it has one."""
    if part is None:
        raise ConfigError(f"InstanceAgent: {name} is required")
    missing = missing_methods(part, protocol)
    if missing:
        hint = " (subclass ibrl.agents.UpdateRuleBase for the no-op end_episode hook)" if name == "update" else ""
        raise ConfigError(f"InstanceAgent: {name} {type(part).__name__} lacks {', '.join(missing)} of the "
                          f"{protocol.__name__} protocol{hint}")
    if isinstance(part, Validating):
        part.validate()


class InstanceAgent(BaseAgent):
    """An instance-based agent built from the pluggable boxes (the diagram atop docs/concepts.md).

    Parameters
    ----------
    observation_space, action_space:
        The environment's spaces (gymnasium); actions must be ``Discrete``.
    metric, selector, estimator, update, policy:
        Objects implementing the protocols of :mod:`ibrl.core.protocols`.
    capacity:
        Chain capacity (``None``: keep every instance).
    initial_q:
        ``Q`` of an instance before its estimate is written.
    seed:
        Seeds the policy; same seed, same stream → same actions and values.
    obs_bins, obs_bins_warmup:
        Cut ``Box`` features into ``obs_bins`` levels (uniform over the
        bounds, or quantiles of the first ``obs_bins_warmup`` observations),
        so hard-match metrics can match them; see
        :class:`ibrl.core.encoders.BinningEncoder`.  ``None``: raw features.
    obs_scale:
        ``"robust"`` or ``"bounds"``: put ``Box`` features in common units
        for a kernel metric (:class:`ibrl.core.encoders.ScalingEncoder`).
    """

    def __init__(
        self,
        observation_space: Any,
        action_space: Any,
        metric: Any,
        selector: Any,
        estimator: Any,
        update: Any,
        policy: Any,
        capacity: int | None = None,
        initial_q: float = 0.0,
        seed: int | None = None,
        obs_bins: int | None = None,
        obs_bins_warmup: int | None = None,
        obs_scale: str | None = None,
    ):
        self.observation_space = observation_space
        self.action_space = action_space
        self.metric = metric
        self.selector = selector
        self.estimator = estimator
        self.update = update
        self.policy = policy
        self.capacity = capacity
        self.initial_q = initial_q
        self.seed = seed
        self.obs_bins = obs_bins
        self.obs_bins_warmup = obs_bins_warmup
        self.obs_scale = obs_scale
        self._setup(observation_space, action_space, seed, obs_bins, obs_bins_warmup, obs_scale)
        # an update rule is either a plain UpdateRule or Bindable (bound to the chain for its episode memory)
        update_protocol = Bindable if isinstance(update, Bindable) else UpdateRule
        for name, part, protocol in (("metric", metric, Metric), ("selector", selector, Selector),
                                     ("estimator", estimator, Estimator), ("update", update, update_protocol),
                                     ("policy", policy, Policy)):
            _check_part(name, part, protocol)
        self.chain = InstanceChain(
            self.encoder.n_features,
            self.n_actions,
            capacity=capacity,
            feature_dtype=self.encoder.dtype,
            initial_q=initial_q,
            global_features=self.encoder.global_features,
            feature_levels=self.encoder.feature_levels,
        )
        if isinstance(metric, ChainChecking):  # e.g. WNNM: do its global features fit?
            metric.check_chain(self.chain)
        self.metric_state = bind_metric(metric, self.chain)
        self.update_state = bind_update(update, self.chain)
        _check_part("update's bound state", self.update_state, BoundUpdate)  # a bindable rule's calls are its state's
        self.policy.seed(seed)
        _kernels.KERNELS.usable()  # compiles the per-step kernels in the background; numpy answers meanwhile
        self._neighbourhood = None
        self._previous = None
        self.true_states = TrueStateStore()  # aligned with the chain's time ids, evicted with it
        self._bind_capabilities()

    #: What :meth:`_bind_capabilities` derives from the parts: never saved, rebuilt on load and on copy.
    _CAPABILITIES = ("_top_k",)

    def _bind_capabilities(self) -> None:
        """Resolve the parts' optional capabilities (:mod:`ibrl.core.protocols`) once, so the step path never asks."""
        self._top_k = isinstance(self.metric_state, TopKCapable) and isinstance(self.selector, TopKRequesting)

    def __getstate__(self) -> dict:
        return {name: value for name, value in self.__dict__.items() if name not in self._CAPABILITIES}

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        if "metric_state" not in state:  # saved before bound states: the metric held its running state
            metric = self.metric
            legacy = metric.pop_legacy_state() if isinstance(metric, HistoryMetric) else {}
            self.metric_state = (metric.state_type.from_legacy(metric, self.chain, legacy) if legacy
                                 else bind_metric(metric, self.chain))
        if "update_state" not in state:  # saved before bound states: an episodic rule held its memory
            rule = self.update
            self.update_state = (rule.state_from_legacy(self.chain) if isinstance(rule, EpisodicUpdate)
                                 else bind_update(rule, self.chain))
        self._bind_capabilities()

    #: Use the metric's exact ``top_k`` shortcut when metric and selector offer it (False: always score and select).
    use_top_k: bool = True

    def _evaluate_newest(self) -> np.ndarray:
        chain = self.chain
        neighbourhood = None
        if self._top_k and self.use_top_k and (spec := self.selector.top_k_request()) is not None:
            neighbourhood = self.metric_state.top_k(*spec)
        if neighbourhood is None:
            positions, scores = self.metric_state.sparse_scores()
            neighbourhood = self.selector.select(chain, positions, scores)
        q = self.estimator.estimate(chain, neighbourhood)
        chain.q_buf[chain.slot_of(chain.newest)] = q
        self._neighbourhood = neighbourhood
        return q

    def begin_episode(self, obs: Any, info: dict | None = None) -> int:
        """Store the episode's first instance and return the first action."""
        self.chain.begin_episode(self.encoder.encode(obs))
        self.true_states.record(self.chain.newest, true_state_of(info), self.chain.start)
        q = self._evaluate_newest()
        self._proposed = self.policy.select(q, self.greedy, PolicyContext(self.chain, self._neighbourhood))
        return self._proposed

    def step(self, obs: Any, reward: float, terminated: bool, truncated: bool, executed_action: int | None = None,
             info: dict | None = None) -> int:
        """Record the transition caused by ``executed_action`` and return the next action."""
        action = self._check_executed(executed_action)
        reward = self._check_reward(reward)
        features = self.encoder.encode(obs)
        previous = self._previous = self._neighbourhood
        # action, reward and features are validated above (encoder built for this chain)
        chain = self.chain
        chain._append_validated(action, features, reward, bool(terminated))
        if info is not None or self.true_states:  # an empty store has nothing to drop for an unknown state
            self.true_states.record(chain.newest, true_state_of(info), chain.start)
        q = self._evaluate_newest()
        if self.learning and previous is not None:
            self.update_state.update(previous, action, reward, q, bool(terminated))
        if terminated or truncated:
            if self.learning:
                self.update_state.end_episode()
            self._proposed = None
            return int(np.argmax(q))
        self._proposed = self.policy.select(q, self.greedy, PolicyContext(self.chain, self._neighbourhood))
        return self._proposed

    # ------------------------------------------------------------ rollouts (predict, evaluate)
    def memory_stamp(self) -> tuple:
        return (self._transitions, self.chain.uid, self.chain.end)

    def _rollout_memory(self):
        if not isinstance(self.metric_state, HistoryState):  # a protocol-only metric has no query: a frozen copy plays
            return super()._rollout_memory()
        # the estimator's own copy: an estimator may keep running state (fallback="max_seen"), and a rollout changes nothing
        return InstanceRollout(self.metric_state.start_query(), copy.deepcopy(self.estimator))

    def _rollout_needs_reward(self) -> bool:
        return not isinstance(self.metric, HistoryMetric) or self.metric.uses_rewards()

    def _rollout_act(self, state, obs, action, reward, info, greedy, done=False) -> int:
        """The step path's score / select / estimate / policy, with the metric's read-only :meth:`~ibrl.metrics.HistoryMetric.query`.

        The rollout's instance is matched against every instance of the
        frozen chain and never stored: its scores, neighbours and ``Q``
        live in the state.
        """
        chain, memory = self.chain, state.memory
        if not isinstance(memory, InstanceRollout):
            return super()._rollout_act(state, obs, action, reward, info, greedy, done)
        features = np.asarray(self.encoder.encode(obs, learn=False), dtype=chain.feature_dtype)
        positions, scores = self.metric_state.query(memory.query, action, features, reward)
        neighbourhood = memory.neighbourhood = self.selector.select(chain, positions, scores)
        q = memory.q = memory.estimator.estimate(chain, neighbourhood)
        memory.true_state = true_state_of(info)
        if done:
            return int(np.argmax(q))
        return state.policy.select(q, greedy, PolicyContext(chain, neighbourhood))

    def rollout_diagnostics(self, state) -> dict:
        """:meth:`neighbourhood_diagnostics` of a rollout's newest instance (its neighbours are the frozen chain's)."""
        if not isinstance(state.memory, InstanceRollout):
            return state.memory.neighbourhood_diagnostics()
        nb, store = state.memory.neighbourhood, self.true_states
        if nb is None:
            return {"purity": float("nan"), "distinct_states": 0, "neighbours": 0}
        return neighbourhood_purity(nb.ids, nb.scores, store.get, state.memory.true_state)

    def learn_from_suppressed(self, action: int, reward: float) -> None:
        """Credit a proposal that a reflex layer vetoed (call right after :meth:`step`).

        The chain records what was executed; this extra update treats the
        vetoed ``action``, taken from the previous instance, as if it had
        ended there with ``reward`` (the reflex penalty), so the learner is
        told directly that proposing it was what summoned the reflex.  An
        option of the experiment loop (``arbiter.penalise_proposal``); off
        by default, as in the paper.
        """
        action = self._check_executed(action)
        reward = self._check_reward(reward)
        if self.learning and self._previous is not None:
            self.update_state.update(self._previous, action, reward, np.zeros(self.n_actions), True)

    def action_values(self) -> np.ndarray:
        """``Q(s_t, ·)`` of the newest instance (a copy)."""
        return self.chain.q_buf[self.chain.slot_of(self.chain.newest)].copy()

    def neighbourhood_diagnostics(self) -> dict:
        """Purity, distinct true states and size of the newest instance's neighbourhood.

        See :func:`ibrl.agents.diagnostics.neighbourhood_purity`; NaN purity
        before the first step, with no neighbours or without recorded true states.
        """
        nb, store = self._neighbourhood, self.true_states
        if nb is None:
            return {"purity": float("nan"), "distinct_states": 0, "neighbours": 0}
        return neighbourhood_purity(nb.ids, nb.scores, store.get, store.get(self.chain.newest))

    def nbytes(self) -> int:
        """Bytes held by the chain and, if it is :class:`~ibrl.core.protocols.MemoryAccounting`, the metric's bound state."""
        state = self.metric_state
        metric_bytes = state.nbytes() if isinstance(state, MemoryAccounting) else 0
        return self.chain.nbytes() + metric_bytes


class InstanceRollout:
    """The instance agent's part of a :class:`~ibrl.agents.base.RolloutState`: the metric's query and the newest neighbourhood."""

    __slots__ = ("query", "estimator", "neighbourhood", "q", "true_state")

    def __init__(self, query, estimator):
        self.query = query  # the rollout's side of the match (ibrl.metrics.base.HistoryQuery)
        self.estimator = estimator  # a copy of the agent's: what a rollout's estimates change stays in the rollout
        self.neighbourhood = None
        self.q = None
        self.true_state = None
