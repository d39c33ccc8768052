"""Envs a state file cannot hold, checkpointed by replaying their episode (ibrl.envs.replay).

Each benchmark env is played with random actions across several episodes;
at a number of steps its checkpoint state goes through a file into a freshly
made env, and the fresh env must return what the original did, bit for bit,
over the next steps, resets included.
"""

from __future__ import annotations

import random

import gymnasium as gym
import numpy as np
import pytest

from ibrl.core.errors import ChainFormatError
from ibrl.envs.replay import EpisodeReplay
from ibrl.experiment import checkpoint as ckpt
from ibrl.experiment.build import make_env
from tests.helpers import same, through_a_file

#: the package each env id needs (the benchmarks extra, which CI installs; highway-env is a dependency)
PACKAGES = {"ibrl/POPGym-v0": "popgym", "ibrl/BsuiteMemoryChain-v0": "bsuite", "ibrl/MiniGrid-v0": "minigrid"}


def needs(env_id: str) -> None:
    if env_id in PACKAGES:
        pytest.importorskip(PACKAGES[env_id])

ENVS = {
    "RepeatPrevious (a deck)": ("ibrl/POPGym-v0", {"task": "RepeatPreviousEasy"}),
    "CountRecall (two decks)": ("ibrl/POPGym-v0", {"task": "CountRecallEasy"}),
    "HigherLower": ("ibrl/POPGym-v0", {"task": "HigherLowerEasy"}),
    "Concentration": ("ibrl/POPGym-v0", {"task": "ConcentrationEasy"}),
    "Battleship (MultiDiscrete actions)": ("ibrl/POPGym-v0", {"task": "BattleshipEasy"}),
    "LabyrinthEscape (global generators)": ("ibrl/POPGym-v0", {"task": "LabyrinthEscapeEasy",
                                                               "max_episode_steps": 20}),
    "Autoencode (previous_action)": ("ibrl/POPGym-v0", {"task": "AutoencodeEasy", "previous_action": True}),
    "PositionOnlyPendulum (Box actions)": ("ibrl/POPGym-v0", {"task": "PositionOnlyPendulumEasy",
                                                              "max_episode_steps": 30}),
    "bsuite memory chain": ("ibrl/BsuiteMemoryChain-v0", {"memory_length": 5, "num_bits": 2}),
    "MiniGrid Memory": ("ibrl/MiniGrid-v0", {"task": "MiniGrid-MemoryS7-v0", "max_steps": 40}),
    "highway-env": ("ibrl/Highway-v0", {"duration": 15}),
}


@pytest.fixture(autouse=True)
def _global_generators_kept():
    """These tests set Python's and numpy's global generators (a Labyrinth draws from them): put them back after."""
    saved = random.getstate(), np.random.get_state()
    yield
    random.setstate(saved[0])
    np.random.set_state(saved[1])


def play(env, actions):
    """Step through ``actions``, resetting (unseeded) after each episode end; the transitions returned."""
    out = []
    for a in actions:
        obs, reward, terminated, truncated, info = env.step(a)
        out.append((obs, reward, terminated, truncated))
        if terminated or truncated:
            out.append(("reset", env.reset()[0]))
    return out


def global_generators():
    return random.getstate(), np.random.get_state()


def set_global_generators(state) -> None:
    random.setstate(state[0])
    np.random.set_state(state[1])


@pytest.mark.parametrize("name", list(ENVS))
def test_a_checkpoint_taken_anywhere_continues_the_env_bit_for_bit(name, tmp_path):
    env_id, kwargs = ENVS[name]
    needs(env_id)
    if "Labyrinth" in name:
        pytest.importorskip("mazelib")
    env = make_env(env_id, **kwargs)
    env.reset(seed=7)
    env.action_space.seed(7)
    actions = [env.action_space.sample() for _ in range(240)]
    compared, resets = 0, 0
    for t in (0, 1, 5, 17, 60, 121, 200):
        state = through_a_file(ckpt.env_state(env), tmp_path)
        assert state["exact"], state.get("why")
        at_checkpoint = global_generators()
        set_global_generators((random.Random(99).getstate(), np.random.RandomState(99).get_state()))  # a new process
        fresh = make_env(env_id, **kwargs)
        assert ckpt.restore_env(fresh, state)
        ahead = actions[t:t + 25]
        resumed = play(fresh, ahead)
        set_global_generators(at_checkpoint)  # the original process goes on where it was
        original = play(env, ahead)
        assert same(resumed, original), f"{name}: from step {t}"
        compared += 1
        resets += sum(1 for x in original if isinstance(x[0], str))
        play(env, actions[t + 25:t + 25 + 15])  # move on, across episode ends
        random.random(), np.random.random()  # other code draws from the global generators: the replay must not redo it
    assert compared == 7 and resets >= 1  # the compared steps crossed an episode end at least once


def test_the_checkpoint_stores_no_layer_beneath_the_replay(tmp_path):
    needs("ibrl/POPGym-v0")
    env = make_env("ibrl/POPGym-v0", task="RepeatPreviousEasy")
    env.reset(seed=0)
    env.step(1)
    env.step(2)
    state = ckpt.env_state(env)
    assert [layer["kind"] for layer in state["layers"]][-1] == "dynamic"
    assert state["layers"][-1]["class"] == "EpisodeReplay"
    assert "RepeatPreviousEasy" not in [layer["class"] for layer in state["layers"]]  # popgym's own class: replayed
    record = state["layers"][-1]["state"]
    assert record["actions"] == [1, 2] and record["start"]["seed"] == 0


class GlobalRandomEnv(gym.Env):
    """Draws its observations from Python's global generator, which no record holds: not replayable."""

    observation_space = gym.spaces.Discrete(1000)
    action_space = gym.spaces.Discrete(2)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return random.randrange(1000), {}

    def step(self, action):
        return random.randrange(1000), 0.0, False, False, {}


def test_a_replay_that_does_not_reproduce_the_episode_raises_instead_of_continuing_elsewhere(tmp_path):
    first, other = random.Random(1), random.Random(2)
    assert [first.randrange(1000) for _ in range(4)][-1] != [other.randrange(1000) for _ in range(4)][-1]
    random.seed(1)
    env = EpisodeReplay(GlobalRandomEnv())
    env.reset(seed=0)
    for _ in range(3):
        env.step(0)
    state = through_a_file(env.get_dynamic_state(), tmp_path)
    random.seed(2)  # the global generator is elsewhere now, as in a resumed process
    with pytest.raises(ChainFormatError, match=r"GlobalRandomEnv: replaying the checkpoint's episode \(3 actions\) "
                                               r"did not end on its last observation"):
        EpisodeReplay(GlobalRandomEnv()).set_dynamic_state(state)


def test_a_record_taken_before_the_first_reset_restores_to_a_fresh_env(tmp_path):
    needs("ibrl/BsuiteMemoryChain-v0")
    env = make_env("ibrl/BsuiteMemoryChain-v0")
    state = through_a_file(ckpt.env_state(env), tmp_path)
    fresh = make_env("ibrl/BsuiteMemoryChain-v0")
    assert ckpt.restore_env(fresh, state)
    assert same(fresh.reset(seed=3)[0], env.reset(seed=3)[0])


# ------------------------------------------------------------ a run stopped and resumed
RUNS = {
    "POPGym CountRecall": ("ibrl/POPGym-v0", ["env=popgym", "env.task=CountRecallEasy"]),
    "bsuite memory_len": ("ibrl/BsuiteMemoryChain-v0", ["env=bsuite_memory_len", "env.memory_length=4"]),
    "MiniGrid Memory": ("ibrl/MiniGrid-v0", ["env=minigrid_memory", "env.max_steps=30"]),
    "highway-env, with its reflex": ("ibrl/Highway-v0", ["env=highway", "env.duration=20", "arbiter=highway_reflex"]),
}


@pytest.mark.parametrize("name", list(RUNS))
def test_a_run_stopped_inside_an_episode_and_resumed_equals_the_run_in_one_go(name, tmp_path):
    """The whole loop: the checkpoint is exact, the resumed run's logs are the uninterrupted run's, line for line."""
    from hydra import compose, initialize_config_module
    from hydra.core.global_hydra import GlobalHydra

    from ibrl.experiment.app import execute
    from ibrl.experiment.run import run

    def cfg(*overrides):
        GlobalHydra.instance().clear()
        with initialize_config_module("ibrl.conf", version_base="1.3"):
            return compose("config", overrides=["train.progress=false", "train.log_interval=0",
                                                "output.plots=false", *overrides])

    env_id, env_overrides = RUNS[name]
    needs(env_id)
    over = ["arbiter=none", *env_overrides, "agent=nsm", "train.steps=300", "train.eval_interval=150",
            "eval.episodes=3", "seed=5"]
    whole = run(cfg(*over), tmp_path / "whole")
    assert run(cfg(*over, "train.stop_at=163"), tmp_path / "split") is None
    payload, _ = ckpt.load_checkpoint(tmp_path / "split" / ckpt.FILENAME)
    assert payload["env"]["exact"] and payload["state"].step == 163
    assert payload["env"]["layers"][-1]["state"]["actions"], "the checkpoint fell on an episode start: move stop_at"
    resumed = execute(cfg(f"resume={tmp_path / 'split'}"), tmp_path / "x", [f"resume={tmp_path / 'split'}"])
    for log in ("episodes.csv", "evaluations.csv"):
        assert (tmp_path / "split" / log).read_text() == (tmp_path / "whole" / log).read_text(), log
    assert resumed["eval_return_mean"] == whole["eval_return_mean"] and resumed["train_steps"] == 300
