"""The continuous results' experiment presets compose to the overrides their rows were chosen with."""

from __future__ import annotations

import pytest
from hydra import compose, initialize_config_module
from hydra.core.global_hydra import GlobalHydra
from omegaconf import OmegaConf


@pytest.fixture()
def hydra_conf():
    GlobalHydra.instance().clear()
    with initialize_config_module("ibrl.conf", version_base="1.3"):
        yield lambda *overrides: OmegaConf.to_container(compose("config", overrides=list(overrides)), resolve=True)
    GlobalHydra.instance().clear()


def test_khepera_continuous_is_the_chosen_overrides(hydra_conf):
    preset = hydra_conf("experiment=khepera_continuous")
    chosen = hydra_conf("env=khepera_continuous", "agent=wnnm", "agent.obs_bins=4", "policy=novelty", "policy.beta=0.5",
                        "update=wnnm_replay", "update.sweeps=3", "update.gamma=0.8")
    for key in ("env", "agent", "metric", "update", "policy", "arbiter", "train", "eval"):
        assert preset[key] == chosen[key], key
    assert preset["env"]["obs_mode"] == "continuous" and preset["train"]["steps"] == 10_000
