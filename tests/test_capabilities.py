"""Declared capabilities (ibrl.core.protocols): resolved once when an agent is built or loaded, never probed per step."""

import ast
import pathlib

import pytest

from ibrl.agents import InstanceAgent, make_agent
from ibrl.agents.estimators import UniformMean
from ibrl.agents.policies import EpsilonGreedy
from ibrl.agents.selectors import TopKSelector
from ibrl.agents.updates import NSMUpdate
from ibrl.core import protocols
from ibrl.core.errors import ConfigError
from ibrl.core import InstanceChain
from ibrl.metrics import NSMMetric
from tests.helpers import CueCorridor

ROOT = pathlib.Path(__file__).resolve().parents[1]

#: Every method a protocol of ibrl.core.protocols declares, optional capabilities included.
PROTOCOL_METHODS = {name for obj in vars(protocols).values()
                    if isinstance(obj, type) and getattr(obj, "_is_protocol", False) and obj is not protocols.Protocol
                    for name in protocols.protocol_methods(obj)}


def test_the_capability_protocols_declare_what_the_agents_use():
    assert {"top_k", "top_k_request", "check_chain", "nbytes", "validate", "end_episode", "learn_from_suppressed",
            "neighbourhood_diagnostics"} <= PROTOCOL_METHODS
    metric, selector = NSMMetric(), TopKSelector()
    state = metric.bind(InstanceChain(2, 2))  # the running state, where the top-K path and the memory are
    assert isinstance(metric, protocols.Bindable)
    assert isinstance(state, protocols.TopKCapable) and isinstance(state, protocols.MemoryAccounting)
    assert isinstance(selector, protocols.TopKRequesting) and not isinstance(selector, protocols.TopKCapable)
    assert protocols.missing_methods(object(), protocols.UpdateRule) == ["update", "end_episode"]


def test_no_getattr_or_hasattr_in_agents_or_metrics_asks_for_a_protocol_method():
    """The regression guard of the step path: a capability is declared in core/protocols.py, never probed by name."""
    probes = []
    for path in sorted((ROOT / "ibrl" / "agents").glob("*.py")) + sorted((ROOT / "ibrl" / "metrics").glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if (isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id in ("getattr", "hasattr")
                    and len(node.args) >= 2 and isinstance(node.args[1], ast.Constant)
                    and node.args[1].value in PROTOCOL_METHODS):
                probes.append(f"{path.relative_to(ROOT)}:{node.lineno} {node.func.id}(..., {node.args[1].value!r})")
    assert probes == []


def recording(inner, hidden=()):
    """``(proxy, looked)``: a proxy with ``inner``'s protocol methods but ``hidden``, and the public names looked up on it.

    The methods are real methods of the proxy's class (isinstance on a runtime protocol reads the class, and
    from Python 3.12 on it does not call ``__getattr__``); ``__getattribute__`` records every lookup.
    """
    looked = []

    def forward(name):
        return lambda self, *args, **kwargs: getattr(inner, name)(*args, **kwargs)

    namespace = {name: forward(name) for name in PROTOCOL_METHODS - set(hidden) if callable(getattr(inner, name, None))}
    namespace["include_current"] = getattr(inner, "include_current", True)

    def __getattribute__(self, name):
        if not name.startswith("_"):
            looked.append(name)
        return object.__getattribute__(self, name)

    namespace["__getattribute__"] = __getattribute__
    return type("Recording", (), namespace)(), looked


def _play(agent, env, steps, seed=0):
    actions = []
    obs, _ = env.reset(seed=seed)
    action = agent.begin_episode(obs)
    for _ in range(steps):
        obs, reward, terminated, truncated, _ = env.step(action)
        actions.append(action)
        action = agent.step(obs, reward, terminated, truncated)
        if terminated or truncated:
            obs, _ = env.reset(seed=seed + len(actions))
            action = agent.begin_episode(obs)
    return actions


def test_the_step_path_asks_a_metric_for_nothing_it_did_not_declare():
    """A metric without bind (so no bound state, no top_k), nbytes or check_chain: the agent finds out once, when built.

    It then asks the metric itself with the chain (the bare Metric protocol), through a MetricOnChain.
    """
    env = CueCorridor()
    metric, looked = recording(NSMMetric(match_reward=False), hidden=("bind", "top_k", "nbytes", "check_chain"))
    agent = InstanceAgent(env.observation_space, env.action_space, metric, TopKSelector(k=2, pool="per_action"),
                          UniformMean(), NSMUpdate(), EpsilonGreedy(), seed=0)
    assert "validate" in looked and not isinstance(metric, protocols.TopKCapable)
    looked.clear()
    _play(agent, env, 40)
    assert set(looked) == {"sparse_scores"}
    assert agent.nbytes() == agent.chain.nbytes()  # a metric that is not MemoryAccounting adds nothing


def test_a_part_without_a_method_of_its_protocol_is_refused_naming_it():
    env = CueCorridor()
    parts = dict(metric=NSMMetric(), selector=TopKSelector(), estimator=UniformMean(), update=NSMUpdate(),
                 policy=EpsilonGreedy())
    selector, _ = recording(TopKSelector(), hidden=("select",))
    with pytest.raises(ConfigError, match=r"^InstanceAgent: selector Recording lacks select of the Selector protocol$"):
        InstanceAgent(env.observation_space, env.action_space, **{**parts, "selector": selector})
    policy, _ = recording(EpsilonGreedy(), hidden=("seed",))
    with pytest.raises(ConfigError, match="policy Recording lacks seed of the Policy protocol"):
        InstanceAgent(env.observation_space, env.action_space, **{**parts, "policy": policy})


def test_resolved_capabilities_are_not_saved_and_come_back_on_load_and_copy(tmp_path):
    env = CueCorridor()
    agent = make_agent("nsm", env.observation_space, env.action_space, seed=3)
    assert agent._top_k is True
    _play(agent, env, 30)
    assert not set(InstanceAgent._CAPABILITIES) & set(agent.__getstate__())
    agent.save(tmp_path / "nsm.agent")
    loaded = InstanceAgent.load(tmp_path / "nsm.agent")
    frozen = agent.frozen_copy()
    assert loaded._top_k is True and frozen._top_k is True
    assert _play(loaded, env, 30, seed=9) == _play(agent, env, 30, seed=9)  # bit-identical after the round trip


def test_an_agent_whose_selector_makes_no_top_k_request_scores_and_selects():
    class Selector(TopKSelector):  # overrides select, so its choice is no longer "the top k": no request
        def select(self, chain, positions, scores):
            return super().select(chain, positions, scores)

    env = CueCorridor()
    metric = NSMMetric(match_reward=False)
    agent = InstanceAgent(env.observation_space, env.action_space, metric, Selector(k=2), UniformMean(), NSMUpdate(),
                          EpsilonGreedy(), seed=0)
    agent.metric_state.top_k = lambda *args: pytest.fail("top_k was called though the selector makes no request")
    assert agent._top_k is True and agent.selector.top_k_request() is None
    _play(agent, env, 20)
    assert len(agent.chain) > 20
