"""Agents: the composed ``InstanceAgent``, its boxes, presets and baselines.

``make_agent(name, observation_space, action_space, seed=None, **params)``
builds one by registry name (``nsm``, ``wnnm``, ``kernel``, ``tabular_q``,
``window_q``, ``random``, ``mfec``, or a plugin's).
"""

from __future__ import annotations

from ibrl.agents.baselines import RandomAgent, TabularQ, WindowQ
from ibrl.agents.estimators import UniformMean, WeightedMean
from ibrl.agents.instance import InstanceAgent
from ibrl.agents.mfec import MFECAgent
from ibrl.agents.policies import EpsilonGreedy, Softmax
from ibrl.agents.presets import kernel_agent, nsm_agent, wnnm_agent
from ibrl.agents.selectors import TopKSelector, top_k
from ibrl.agents.updates import NSMUpdate, QUpdate, WNNMUpdate, make_update
from ibrl.core.registry import AGENTS

AGENTS.register("instance", InstanceAgent)
AGENTS.register("nsm", nsm_agent)
AGENTS.register("wnnm", wnnm_agent)
AGENTS.register("kernel", kernel_agent)
AGENTS.register("tabular_q", TabularQ)
AGENTS.register("window_q", WindowQ)
AGENTS.register("random", RandomAgent)
AGENTS.register("mfec", MFECAgent)


def make_agent(name: str, observation_space, action_space, seed: int | None = None, **params):
    """Build the agent registered as ``name``; unknown names list the available ones."""
    return AGENTS.get(name)(observation_space, action_space, seed=seed, **params)


__all__ = [
    "InstanceAgent", "TopKSelector", "top_k", "WeightedMean", "UniformMean", "WNNMUpdate", "NSMUpdate",
    "QUpdate", "EpsilonGreedy", "Softmax", "TabularQ", "WindowQ", "RandomAgent", "MFECAgent",
    "nsm_agent", "wnnm_agent", "kernel_agent", "make_agent", "make_update", "AGENTS",
]
