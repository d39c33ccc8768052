"""Tests of POMDPEnv (ibrl.envs.pomdp.env) and the gymnasium ids."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from ibrl.core.errors import ResetNeeded
from gymnasium.utils.env_checker import check_env

import ibrl  # noqa: F401  (registers the ids)
from ibrl.core.errors import ConfigError, UnknownNameError
from ibrl.envs.pomdp import PROBLEMS, InvalidActionError, POMDPEnv, POMDPModel, load_problem, parse_pomdp

REFERENCE = Path(__file__).resolve().parents[2] / "shared" / "pomdp-reference"
IDS = {
    "tiger": "ibrl/Tiger-v0",
    "mccallum_maze": "ibrl/McCallumMaze-v0",
    "cheese_maze": "ibrl/CheeseMaze-v0",
    "shuttle": "ibrl/Shuttle-v0",
    "maze4x3": "ibrl/Maze4x3-v0",
}


@pytest.mark.parametrize("name", sorted(IDS))
def test_registered_ids_pass_check_env(name):
    env = gym.make(IDS[name])
    assert env.unwrapped.problem == name
    check_env(env.unwrapped, skip_render_check=False)
    m = env.unwrapped.model
    assert env.observation_space == gym.spaces.Discrete(m.n_observations)
    assert env.action_space == gym.spaces.Discrete(m.n_actions)
    env.close()


def test_generic_id_with_path_and_model():
    path = resources.files("ibrl.envs.pomdp.problems").joinpath("shuttle.POMDP")
    env = gym.make("ibrl/POMDP-v0", path=str(path))
    check_env(env.unwrapped)
    assert env.unwrapped.max_episode_steps == 1000 and env.unwrapped.terminal_states == ()
    env2 = gym.make("ibrl/POMDP-v0", model=load_problem("tiger"), terminal_actions=["open-left", "open-right"])
    check_env(env2.unwrapped)


@pytest.mark.skipif(not REFERENCE.is_dir(), reason=f"reference .POMDP files not found at {REFERENCE}")
def test_hallway_env_from_reference_file():
    env = gym.make("ibrl/POMDP-v0", path=REFERENCE / "Hallway.pomdp", terminal_states=[56, 57, 58, 59]).unwrapped
    check_env(env)
    obs, info = env.reset(seed=1)
    for _ in range(2000):
        obs, r, term, trunc, info = env.step(env.action_space.sample())
        assert term == (info["state"] >= 56)
        assert r == (1.0 if term else 0.0)
        if term or trunc:
            env.reset()


def test_constructor_errors():
    with pytest.raises(ConfigError, match="exactly one of"):
        POMDPEnv()
    with pytest.raises(ConfigError, match="exactly one of"):
        POMDPEnv(problem="tiger", model=load_problem("tiger"))
    with pytest.raises(UnknownNameError, match="problems are: cheese_maze, maze4x3, mccallum_maze, shuttle, tiger"):
        POMDPEnv(problem="tigre")
    with pytest.raises(ConfigError, match="unknown state 'nowhere'"):
        POMDPEnv(problem="cheese_maze", terminal_states=["nowhere"])
    with pytest.raises(ConfigError, match="max_episode_steps"):
        POMDPEnv(problem="tiger", max_episode_steps=-3)
    with pytest.raises(ConfigError, match="render_mode"):
        POMDPEnv(problem="tiger", render_mode="human")
    with pytest.raises(ConfigError, match="POMDPModel"):
        POMDPEnv(model="tiger.POMDP")  # type: ignore[arg-type]


def test_step_errors():
    env = POMDPEnv(problem="tiger")
    with pytest.raises(ResetNeeded):
        env.step(0)
    env.reset(seed=0)
    with pytest.raises(InvalidActionError, match=r"action 3 out of range: this env has 3 actions \(0..2: listen, open-left, open-right\)"):
        env.step(3)
    with pytest.raises(InvalidActionError, match="out of range"):
        env.step(-1)
    with pytest.raises(InvalidActionError, match="must be an integer"):
        env.step(1.0)
    assert isinstance(InvalidActionError("x"), ValueError)
    env.step(np.int64(2))  # numpy integers are fine


def rollout(env, seed, n=300):
    obs, info = env.reset(seed=seed)
    out = [(obs, info["state"])]
    rng = np.random.default_rng(seed)
    for _ in range(n):
        obs, r, term, trunc, info = env.step(int(rng.integers(env.action_space.n)))
        out.append((obs, r, term, trunc, info["state"]))
        if term or trunc:
            obs, info = env.reset()
            out.append((obs, info["state"]))
    return out


@pytest.mark.parametrize("name", sorted(PROBLEMS))
def test_same_seed_same_trajectory(name):
    a, b = POMDPEnv(problem=name), POMDPEnv(problem=name)
    assert rollout(a, 7) == rollout(b, 7)
    assert rollout(a, 7) == rollout(a, 7)  # reseeding restarts the stream
    if name != "shuttle":  # shuttle always starts docked; others differ with the seed quickly
        assert rollout(a, 7) != rollout(a, 8)


def test_tiger_frequencies_match_model():
    env = POMDPEnv(problem="tiger", max_episode_steps=0)
    m = env.model
    env.reset(seed=123)
    n = 30_000
    rng = np.random.default_rng(0)
    counts_T = np.zeros((3, 2, 2))
    counts_O = np.zeros((3, 2, 2))
    s = env.state
    for _ in range(n):
        a = int(rng.integers(3))
        o, r, term, trunc, info = env.step(a)
        s2 = info["state"]
        counts_T[a, s, s2] += 1
        counts_O[a, s2, o] += 1
        assert r == m.reward(a, s, s2, o)
        assert not (term or trunc)
        s = s2
    for counts, P in ((counts_T, m.T), (counts_O, m.O)):
        totals = counts.sum(axis=2, keepdims=True)
        assert totals.min() > 2000
        freq = counts / totals
        sigma = np.sqrt(P * (1 - P) / totals)
        assert np.all(np.abs(freq - P) <= 4 * sigma + 1e-12), (freq, P)


def test_shuttle_transition_frequencies_match_model():
    env = POMDPEnv(problem="shuttle", max_episode_steps=0)
    m = env.model
    env.reset(seed=5)
    counts = np.zeros_like(m.T)
    rng = np.random.default_rng(1)
    s = env.state
    for _ in range(40_000):
        a = int(rng.integers(3))
        _, _, _, _, info = env.step(a)
        counts[a, s, info["state"]] += 1
        s = info["state"]
    seen = counts.sum(axis=2) > 500
    freq = counts / np.maximum(counts.sum(axis=2, keepdims=True), 1)
    assert seen.sum() >= 20
    np.testing.assert_allclose(freq[seen], m.T[seen], atol=0.05)
    np.testing.assert_array_equal(freq[seen] > 0, m.T[seen] > 0)  # never a zero-probability state


def test_reset_observation_rules():
    n = 4000
    # tiger: by default the first observation carries no information
    env = POMDPEnv(problem="tiger")
    first = [(o, info["state"]) for o, info in (env.reset(seed=i) for i in range(n))]
    agree = np.mean([o == s for o, s in first])
    assert abs(agree - 0.5) < 0.05
    env = POMDPEnv(problem="tiger", reset_observation="listen")
    first = [(o, info["state"]) for o, info in (env.reset(seed=i) for i in range(n))]
    assert abs(np.mean([o == s for o, s in first]) - 0.85) < 0.03
    # mazes: the first observation is the start cell's walls
    env = POMDPEnv(problem="mccallum_maze")
    m = env.model
    for i in range(50):
        o, info = env.reset(seed=i)
        assert m.O[0, info["state"], o] == 1.0
        assert m.state_names[info["state"]] != "goal"
    o, info = env.reset(seed=0, options={"state": "c3"})
    assert info["state"] == m.state_names.index("c3") and m.observation_names[o] == "walls-NS"


def drive(env, start, moves):
    o, info = env.reset(seed=0, options={"state": start})
    out = []
    for mv in moves:
        out.append(env.step(env.model.action_names.index(mv)))
    return out


def test_mccallum_goal_terminates():
    env = POMDPEnv(problem="mccallum_maze")
    m = env.model
    steps = drive(env, "down1", ["west", "north", "east", "east", "east", "east", "south"])
    *before, last = steps
    assert [s[2] for s in before] == [False] * 6
    assert before[0][1] == -1.0  # bumped into the wall
    assert all(s[1] == pytest.approx(-0.1) for s in before[1:])
    o, r, term, trunc, info = last
    assert term and not trunc and r == 10.0
    assert m.state_names[info["state"]] == "goal" and m.observation_names[o] == "walls-ESW"


def test_continuing_mode_resets_through_the_file():
    env = POMDPEnv(problem="cheese_maze", terminal_states=(), max_episode_steps=0)
    m = env.model
    steps = drive(env, "c2", ["south", "south", "north"])
    assert [s[2] for s in steps] == [False, False, False]
    assert steps[1][1] == 10.0 and m.state_names[steps[1][4]["state"]] == "cheese"
    assert m.observation_names[steps[1][0]] == "cheese"
    assert m.state_names[steps[2][4]["state"]] != "cheese" and steps[2][1] == 0.0  # T: * : cheese reset


def test_maze4x3_terminals_and_truncation():
    env = POMDPEnv(problem="maze4x3")
    m = env.model
    env.reset(seed=3)
    ends = {"plus1": 0, "minus1": 0}
    steps = 0
    for _ in range(20_000):
        o, r, term, trunc, info = env.step(env.action_space.sample())
        name = m.state_names[info["state"]]
        steps += 1
        assert term == (name in ends)
        if term:
            ends[name] += 1
            assert r == (1.0 if name == "plus1" else -1.0)
        else:
            assert r == pytest.approx(-0.04)
        assert trunc == (steps == 100)
        if term or trunc:
            env.reset()
            steps = 0
    assert ends["plus1"] > 50 and ends["minus1"] > 50


def test_truncation_and_terminal_actions():
    env = POMDPEnv(problem="tiger", max_episode_steps=5)
    env.reset(seed=0)
    flags = [env.step(0)[3] for _ in range(5)]
    assert flags == [False, False, False, False, True]
    env = POMDPEnv(problem="tiger", max_episode_steps=0)
    env.reset(seed=0)
    assert not any(env.step(0)[3] for _ in range(3000))
    env = POMDPEnv(problem="tiger", terminal_actions=["open-left"])
    env.reset(seed=0)
    assert env.step(0)[2] is False and env.step(2)[2] is False and env.step(1)[2] is True


def test_cost_files_negate():
    text = "discount: 0.9\nvalues: cost\nstates: 1\nactions: 1\nobservations: 1\nT: 0 identity\nO: 0 uniform\nR: 0 : 0 : 0 : 0 2.5\n"
    env = POMDPEnv(model=parse_pomdp(text))
    env.reset(seed=0)
    assert env.step(0)[1] == -2.5


def test_render_ansi():
    env = POMDPEnv(problem="shuttle", render_mode="ansi")
    env.reset(seed=0)
    assert env.render() == "t=0 state=docked last action=- observation=dock reward=0"
    env.step(1)
    assert env.render().startswith("t=1 state=mrv-back last action=GoForward observation=nothing")
    assert POMDPEnv(problem="shuttle").render() is None


def test_big_model_uses_array_rows():
    S = 1200  # beyond the python-list limit for the cumulative tables
    T = np.full((3, S, S), 1.0 / S)
    O = np.full((3, S, 2), 0.5)  # noqa: E741
    m = POMDPModel(T=T, O=O, R=np.zeros((1, 1, 1, 1)), start=np.full(S, 1.0 / S))
    env = POMDPEnv(model=m, max_episode_steps=10)
    env.reset(seed=0)
    states = [env.step(0)[4]["state"] for _ in range(9)]
    assert all(0 <= s < S for s in states) and len(set(states)) > 5


@pytest.mark.parametrize("name", sorted(PROBLEMS))
def test_info_true_state_is_the_hidden_state(name):
    env = POMDPEnv(problem=name)
    obs, info = env.reset(seed=3)
    assert info["true_state"] == info["state"] == env.state and isinstance(info["true_state"], int)
    rng = np.random.default_rng(3)
    for _ in range(200):
        obs, r, term, trunc, info = env.step(int(rng.integers(env.action_space.n)))
        assert info["true_state"] == info["state"] == env.state and isinstance(info["true_state"], int)
        if term or trunc:
            obs, info = env.reset()
            assert info["true_state"] == env.state
