"""Composition of the Hydra config tree (``hydra.compose`` on the packaged ``ibrl.conf``)."""

from __future__ import annotations

import inspect
from importlib import resources

import pytest
from hydra import compose, initialize_config_module
from hydra.core.global_hydra import GlobalHydra
from hydra.errors import ConfigCompositionException, MissingConfigException
from hydra.utils import get_class, get_method
from omegaconf import OmegaConf

from ibrl.experiment.build import build_agent, build_arbiter, build_env
from ibrl.experiment.schema import SCHEMAS


def _options(group: str) -> list[str]:
    folder = resources.files("ibrl.conf") / group
    return sorted(p.name[: -len(".yaml")] for p in folder.iterdir() if p.name.endswith(".yaml"))


AGENTS = _options("agent")
ENVS = _options("env")
METRICS = _options("metric")
UPDATES = _options("update")
POLICIES = _options("policy")
ARBITERS = _options("arbiter")
EXPERIMENTS = _options("experiment")


@pytest.fixture()
def hydra_conf():
    GlobalHydra.instance().clear()
    with initialize_config_module("ibrl.conf", version_base="1.3"):
        yield lambda *overrides: compose("config", overrides=list(overrides))
    GlobalHydra.instance().clear()


def test_expected_presets_exist():
    assert {"nsm", "wnnm", "kernel", "instance", "tabular_q", "window_q", "random", "phototaxis"} <= set(AGENTS)
    assert {"khepera", "khepera_continuous", "tiger", "mccallum_maze", "cheese_maze", "shuttle", "maze4x3",
            "highway"} <= set(ENVS)
    assert {"nsm", "wnnm", "rbf", "hamming"} <= set(METRICS)
    assert {"khepera_paper"} <= set(EXPERIMENTS)


def test_default_is_the_khepera_paper_experiment(hydra_conf):
    cfg = hydra_conf()
    assert cfg.experiment.name == "khepera_paper"
    assert cfg.env.id == "ibrl/KheperaLight-v0" and cfg.env.obs_mode == "discrete"
    assert cfg.agent._target_ == "ibrl.agents.InstanceAgent"
    assert cfg.metric._target_ == "ibrl.metrics.WNNMMetric"
    assert cfg["update"]._target_ == "ibrl.agents.WNNMUpdate"
    assert cfg.policy.epsilon == 0.1
    assert cfg.train.steps == 10_000 and cfg.eval.max_steps == 100 and cfg.eval.greedy
    assert list(cfg.arbiter.layers) == ["reflex"] and cfg.arbiter.reflex_penalty == -0.25 and cfg.arbiter.penalise_proposal
    assert cfg.env.max_episode_steps == 100  # the env's default since issue #3 (was 1000)
    resolved = OmegaConf.to_container(cfg, resolve=True)
    assert resolved["agent"]["metric"] == resolved["metric"]


@pytest.mark.parametrize("agent", AGENTS)
@pytest.mark.parametrize("experiment", EXPERIMENTS)
def test_every_agent_with_every_experiment_composes(hydra_conf, agent, experiment):
    cfg = hydra_conf(f"agent={agent}", f"experiment={experiment}")
    OmegaConf.to_container(cfg, resolve=True, throw_on_missing=False)
    get_method(cfg.agent._target_) if "." in cfg.agent._target_ else None


@pytest.mark.parametrize("env", ENVS)
def test_every_env_composes(hydra_conf, env):
    cfg = hydra_conf(f"env={env}", *(["env.id=FrozenLake-v1"] if env == "gym" else []),
                     *(["env.path=x.POMDP"] if env == "pomdp_file" else []))
    assert cfg.env._target_ == "ibrl.experiment.build.make_env"


@pytest.mark.parametrize("metric", METRICS)
@pytest.mark.parametrize("update", UPDATES)
@pytest.mark.parametrize("policy", POLICIES)
def test_instance_agent_composes_every_box(hydra_conf, metric, update, policy):
    cfg = hydra_conf("agent=instance", f"metric={metric}", f"update={update}", f"policy={policy}", "env=khepera")
    env = build_env(cfg.env)
    agent = build_agent(cfg.agent, env, cfg.seed)
    assert type(agent.metric).__name__.lower().startswith(metric[:3])
    obs, info = env.reset(seed=0)
    agent.step(*env.step(agent.begin_episode(obs, info))[:4])


@pytest.mark.parametrize("arbiter", ARBITERS)
def test_arbiters_build(hydra_conf, arbiter):
    cfg = hydra_conf(f"arbiter={arbiter}")
    arb = build_arbiter(cfg.arbiter)
    assert [layer.name for layer in arb.layers] == list(cfg.arbiter.layers)


@pytest.mark.parametrize(
    "overrides, check",
    [
        (["agent=nsm"], lambda c: c.metric._target_.endswith("NSMMetric") and c.agent.selector.pool == "per_action"),
        (["agent=wnnm", "metric.local_weight=0.25"], lambda c: c.metric.local_weight == 0.25),
        (["agent=instance", "metric=rbf", "update=wnnm", "env=khepera_continuous"],
         lambda c: c.metric._target_.endswith("RBFMetric") and c.env.obs_mode == "continuous"),
        (["agent=nsm", "metric=hamming"], lambda c: c.metric._target_.endswith("HammingMetric")),
        (["agent=tabular_q"], lambda c: c.metric is None and c.agent._target_.endswith("TabularQ")),
        (["arbiter=none"], lambda c: len(c.arbiter.layers) == 0),
        (["arbiter.layers.reflex.side_threshold=800"], lambda c: c.arbiter.layers.reflex.side_threshold == 800),
        (["env=gym", "env.id=FrozenLake-v1", "+env.is_slippery=false"], lambda c: c.env.is_slippery is False),
    ],
)
def test_presets_compose(hydra_conf, overrides, check):
    assert check(hydra_conf(*overrides))


def test_typo_in_a_key_names_the_key(hydra_conf):
    with pytest.raises(ConfigCompositionException, match=r"Could not override 'metric\.locl_weight'"):
        hydra_conf("metric.locl_weight=1")


def test_wrong_type_names_the_key(hydra_conf):
    with pytest.raises(ConfigCompositionException, match=r"metric\.local_weight=abc") as info:
        hydra_conf("metric.local_weight=abc")
    assert "local_weight" in str(info.value.__cause__)


def test_unknown_option_lists_the_valid_ones(hydra_conf):
    with pytest.raises(MissingConfigException) as info:
        hydra_conf("metric=wnmm")
    text = str(info.value)
    assert "Could not find 'metric/wnmm'" in text
    for name in ("hamming", "nsm", "rbf", "wnnm"):
        assert f"\t{name}\n" in text
    assert "schema" not in text.split("Available options")[1].split("Config search path")[0]


def _defaults(cls) -> dict:
    return {p.name: p.default for p in inspect.signature(cls).parameters.values()
            if p.default is not p.empty and p.name not in ("seed",)}


@pytest.mark.parametrize(
    "group, name",
    [(g, n) for g, nodes in SCHEMAS.items() for n in nodes if g not in ("arbiter", "experiment", "env")],
)
def test_schemas_match_the_constructors(group, name):
    """Every schema field is a constructor parameter with the same default (no silent drift)."""
    node = OmegaConf.to_container(OmegaConf.structured(SCHEMAS[group][name]))
    target = get_class(node.pop("_target_"))
    defaults = _defaults(target)
    params = set(inspect.signature(target).parameters)
    for key, value in node.items():
        assert key in params, f"{group}/{name}: {key} is not a parameter of {target.__name__}"
        if key in defaults and not isinstance(value, (dict, str)) or (key in defaults and isinstance(value, str)
                                                                          and "${" not in value):
            expected = defaults[key]
            expected = list(expected) if isinstance(expected, tuple) else expected
            assert value == expected, f"{group}/{name}: {key} default {value!r} != {expected!r}"


def test_env_schemas_match_the_khepera_constructor():
    from ibrl.envs.khepera import KheperaLightEnv

    node = OmegaConf.to_container(OmegaConf.structured(SCHEMAS["env"]["khepera"]))
    defaults = _defaults(KheperaLightEnv)
    for key, value in node.items():
        if key in ("_target_", "id"):
            continue
        if key == "layout":  # all null: the room as shipped, as the constructor's None
            from ibrl.envs.khepera import RoomLayout

            assert RoomLayout.from_config(value, node["room"]) == RoomLayout.named(node["room"])
            continue
        expected = defaults[key]
        assert value == (list(expected) if isinstance(expected, tuple) else expected), key


def test_plugin_nodes_follow_the_constructor_signature():
    from ibrl.experiment.plugins import node_for

    def my_agent(observation_space, action_space, seed=None, k: int = 3, name: str = "x", rate=None,
                 widths=(1, 2), required: float = 0.0):
        return None

    node = OmegaConf.structured(node_for(my_agent, "agent", "my_agent"))
    assert node._target_.endswith("test_plugin_nodes_follow_the_constructor_signature.<locals>.my_agent")
    assert set(node) == {"_target_", "k", "name", "rate", "widths", "required"}
    assert node.k == 3 and node.widths == [1, 2] and node.rate is None
    with pytest.raises(Exception, match="k"):
        node.k = "many"  # typed from the annotation
    from ibrl.metrics import WNNMMetric

    metric = OmegaConf.structured(node_for(WNNMMetric, "metric", "wnnm_copy"))
    assert metric.local_weight == 0.5 and metric.global_features is None
    assert metric._target_ == "ibrl.metrics.hard_match.WNNMMetric"
