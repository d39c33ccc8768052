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
from ibrl.experiment.plugins import node_for
from ibrl.experiment.schema import builtin_parts, env_node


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
    assert cfg.experiment.name == ""  # derived at run time from the env and the agent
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


PARTS = builtin_parts()


@pytest.mark.parametrize("group, name", [(g, n) for g, names in PARTS.items() for n in names if g != "env"])
def test_schemas_are_the_constructors(group, name):
    """Every schema node has exactly the constructor's config-able parameters, with its defaults."""
    node = OmegaConf.to_container(OmegaConf.structured(node_for(PARTS[group][name], group, name)))
    target = get_method(node.pop("_target_"))
    defaults = _defaults(target)
    params = [p for p in inspect.signature(target).parameters
              if p not in ("observation_space", "action_space", "seed", "render_mode")]
    assert list(node) == params, f"{group}/{name}: fields {list(node)} != parameters {params}"
    for key, value in node.items():
        if key in defaults and not (isinstance(value, (dict, str)) and (isinstance(value, dict) or "${" in value)):
            expected = defaults[key]
            expected = list(expected) if isinstance(expected, tuple) else expected
            assert value == expected, f"{group}/{name}: {key} default {value!r} != {expected!r}"


def test_phototaxis_schema_has_max_turns():
    """The hand-written PhototaxisConf had drifted from the constructor (no max_turns); a generated one cannot."""
    node = OmegaConf.structured(node_for(PARTS["layer"]["phototaxis"], "layer", "phototaxis"))
    assert node.max_turns == inspect.signature(get_class(node._target_)).parameters["max_turns"].default


def test_env_schemas_match_the_khepera_constructor():
    from ibrl.envs.khepera import KheperaLightEnv

    node = OmegaConf.to_container(OmegaConf.structured(env_node("khepera", "ibrl/KheperaLight-v0")))
    defaults = _defaults(KheperaLightEnv)
    assert set(node) == {"_target_", "id", "action_repeat"} | set(defaults) - {"render_mode"}
    assert node["action_repeat"] == 1  # make_env's own option, not the env's
    for key, value in node.items():
        if key in ("_target_", "id", "action_repeat"):
            continue
        if key == "layout":  # all null: the room as shipped, as the constructor's None
            from ibrl.envs.khepera import RoomLayout

            assert value and all(v is None for v in value.values()), f"layout node not all null: {value}"
            assert RoomLayout.from_config(value, node["room"]) == RoomLayout.named(node["room"])
            continue
        expected = defaults[key]
        assert value == (list(expected) if isinstance(expected, tuple) else expected), key


def test_env_schema_leaves_out_what_the_gym_spec_sets():
    node = OmegaConf.structured(env_node("pomdp", "ibrl/Tiger-v0"))
    assert "problem" not in node and node.id == "ibrl/Tiger-v0" and node.max_episode_steps is None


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


# ------------------------------------------------------------------ presets: Python <-> YAML


def test_preset_yamls_are_generated_from_the_python_presets():
    """Python -> YAML: each preset's file is exactly what PRESETS says (regenerate: python -m ibrl.experiment.schema)."""
    from ibrl.agents.presets import PRESETS
    from ibrl.experiment.schema import preset_yaml

    for name in PRESETS:
        text = (resources.files("ibrl.conf") / "agent" / f"{name}.yaml").read_text()
        assert text == preset_yaml(name), f"agent/{name}.yaml differs from PRESETS[{name!r}]"


def _box_params(agent) -> dict:
    return {box: (type(getattr(agent, box)).__name__, getattr(agent, box).get_params())
            for box in ("metric", "selector", "estimator", "update", "policy")}


@pytest.mark.parametrize("name", AGENTS)
def test_every_instance_agent_yaml_is_a_python_preset_that_builds_the_same_agent(hydra_conf, name):
    """YAML -> Python: an InstanceAgent composition in agent/*.yaml is a preset, and both build the same agent."""
    from ibrl.agents import make_agent
    from ibrl.agents.presets import PRESETS

    cfg = hydra_conf(f"agent={name}", "env=tiger", "arbiter=none")
    if cfg.agent._target_ != "ibrl.agents.InstanceAgent" or name == "instance":
        return  # a baseline (its class is its own schema) or the free composition
    assert name in PRESETS, f"agent/{name}.yaml composes an InstanceAgent but PRESETS has no {name!r}"
    env = build_env(cfg.env)
    from_yaml = build_agent(cfg.agent, env, 0)
    from_python = make_agent(name, env.observation_space, env.action_space, seed=0)
    assert _box_params(from_yaml) == _box_params(from_python)
    assert (from_yaml.capacity, from_yaml.initial_q) == (from_python.capacity, from_python.initial_q)


def test_every_registered_agent_has_a_yaml():
    from ibrl.core.registry import AGENTS as REGISTRY

    builtin = [n for n in REGISTRY.names() if n not in REGISTRY.plugin_names()]
    assert set(builtin) <= set(AGENTS), set(builtin) - set(AGENTS)


# ------------------------------------------------------------------ generated nodes


def test_a_plain_yaml_part_is_typed_from_its_target(tmp_path):
    """A new part needs only its YAML with a _target_: every parameter is settable and checked at composition."""
    from hydra.core.config_store import ConfigStore

    from ibrl.experiment.schema import yaml_part_nodes

    (tmp_path / "update").mkdir()
    (tmp_path / "update" / "plain_q_for_test.yaml").write_text("# a part in YAML only\n_target_: ibrl.agents.QUpdate\nalpha: 0.3\n")
    nodes = yaml_part_nodes(tmp_path)
    assert set(nodes) == {("update", "plain_q_for_test")}
    store = ConfigStore.instance()
    store.store(group="update", name="plain_q_for_test", node=nodes[("update", "plain_q_for_test")])
    GlobalHydra.instance().clear()
    try:
        with initialize_config_module("ibrl.conf", version_base="1.3"):
            cfg = compose("config", overrides=["agent=instance", "update=plain_q_for_test", "update.gamma=0.5"])
            assert (cfg["update"].alpha, cfg["update"].gamma) == (0.3, 0.5)  # gamma not in the file: the signature's
            with pytest.raises(ConfigCompositionException, match="alpah"):
                compose("config", overrides=["update=plain_q_for_test", "update.alpah=0.1"])
            with pytest.raises(ConfigCompositionException, match=r"update\.alpha=abc"):
                compose("config", overrides=["update=plain_q_for_test", "update.alpha=abc"])
    finally:
        # the store is the process's: later tests in this worker (the --help text) must not see the test's part
        store.repo["update"].pop("plain_q_for_test.yaml", None)
        GlobalHydra.instance().clear()


def test_the_shipped_plain_parts_are_read_through_their_generated_nodes(hydra_conf):
    cfg = hydra_conf("metric=nsm", "metric.match_reward=false", "update=q", "update.gamma=0.5", "policy=softmax")
    assert cfg.metric == {"_target_": "ibrl.metrics.NSMMetric", "match_reward": False, "include_current": True,
                          "match_action": True, "match_observation": True}
    assert cfg["update"].gamma == 0.5 and cfg.policy.temperature == 1.0
    with pytest.raises(ConfigCompositionException, match=r"policy\.temperature=hot"):
        hydra_conf("policy=softmax", "policy.temperature=hot")


def test_a_plain_yaml_part_with_a_wrong_key_is_refused_naming_the_file(tmp_path):
    from ibrl.core import ConfigError
    from ibrl.experiment.schema import yaml_part_nodes

    (tmp_path / "metric").mkdir()
    (tmp_path / "metric" / "typo.yaml").write_text("_target_: ibrl.metrics.NSMMetric\nmatch_rewrd: false\n")
    with pytest.raises(ConfigError, match=r"metric/typo.yaml: \['match_rewrd'\] are not parameters of ibrl.metrics.NSMMetric"):
        yaml_part_nodes(tmp_path)


def test_help_lists_the_groups_a_user_chooses():
    from ibrl.experiment.schema import user_config_groups

    text = user_config_groups()
    groups = [line.split(":")[0] for line in text.splitlines()]
    assert {"agent", "env", "metric", "update", "policy", "arbiter", "experiment"} <= set(groups)
    assert not any(g.startswith(("schema", "hydra")) for g in groups)
    metrics = next(line for line in text.splitlines() if line.startswith("metric: "))
    assert {"hamming", "nsm", "rbf", "wnnm"} <= set(metrics[len("metric: "):].split(", "))


@pytest.mark.slow
def test_ibrl_help_hides_the_schema_groups(tmp_path):
    import subprocess
    import sys

    done = subprocess.run([sys.executable, "-m", "ibrl", "--help"], cwd=tmp_path, capture_output=True, text=True,
                          check=True, timeout=120)
    groups = done.stdout.split("== Configuration groups ==")[1].split("== Config ==")[0]
    assert "agent: " in groups and "metric: " in groups and "update: " in groups
    assert "schema" not in groups and "hydra/" not in groups
    # the plain YAML parts are read through their generated nodes (the search-path plugin is in
    # place even in an editable install), not by Hydra's deprecated same-name schema matching
    assert "validated against ConfigStore schema" not in done.stderr, done.stderr


def test_the_bare_command_and_experiment_khepera_paper_run_the_same_settings(hydra_conf):
    bare = OmegaConf.to_container(hydra_conf(), resolve=True)
    paper = OmegaConf.to_container(hydra_conf("experiment=khepera_paper"), resolve=True)
    assert paper.pop("experiment")["name"] == "khepera_paper" and bare.pop("experiment")["name"] == ""
    assert bare == paper


@pytest.mark.parametrize("env", ["gym", "tiger", "pomdp_file", "mccallum_maze"])
def test_another_env_carries_none_of_the_kheperas_settings(hydra_conf, env):
    cfg = hydra_conf(f"env={env}", *(["env.id=CartPole-v1"] if env == "gym" else []),
                     *(["env.path=x.POMDP"] if env == "pomdp_file" else []))
    assert dict(cfg.arbiter.layers) == {} and cfg.arbiter.reflex_penalty is None and not cfg.arbiter.penalise_proposal
    assert dict(cfg.eval.figures) == {} and cfg.experiment.name == ""
    text = OmegaConf.to_yaml(cfg).lower()
    assert "khepera" not in text and "reach_radius" not in text
