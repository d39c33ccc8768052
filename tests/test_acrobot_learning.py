"""Acrobot-v1 learned end to end from ``experiment=acrobot`` (MFEC, each action held for 4 env steps)."""

from __future__ import annotations

import pytest
from hydra import compose, initialize_config_module
from hydra.core.global_hydra import GlobalHydra

from ibrl.experiment.app import register
from ibrl.experiment.run import run

#: Measured with seed 120 (a choosing seed; docs/results/continuous/README.md): the preset's greedy return
#: after its 5,000 decisions (at most 20,000 env steps) is -112.2; random play with the same repeat -461.1.
#: The test asks for -200 and a lead of 150 over random play: one bad evaluation episode may not fail it,
#: a policy that never swings up (-500) or chatters in place does.
SEED = 120


def _cfg(*overrides):
    register()
    GlobalHydra.instance().clear()
    try:
        with initialize_config_module("ibrl.conf", version_base="1.3"):
            return compose("config", overrides=["experiment=acrobot", *overrides, f"seed={SEED}", "train.progress=false",
                                                "train.eval_interval=0", "train.log_interval=0", "output.plots=false",
                                                "output.checkpoint=false"])
    finally:
        GlobalHydra.instance().clear()


@pytest.mark.slow
def test_the_acrobot_preset_swings_up_and_random_play_does_not(tmp_path):
    mfec = run(_cfg(), tmp_path / "mfec")
    rand = run(_cfg("agent=random"), tmp_path / "random")
    assert mfec["eval_return_mean"] >= -200.0, mfec
    assert mfec["eval_return_mean"] >= rand["eval_return_mean"] + 150.0, (mfec, rand)
