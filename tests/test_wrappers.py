"""ibrl.envs.wrappers (Discrete actions for any env) and the encoder's Tuple/Dict fast path."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from hypothesis import given, settings, strategies as st

from ibrl.core import ConfigError, InvalidActionError, make_encoder
from ibrl.envs.wrappers import ActionRepeat, DiscretizeBoxAction, FlattenMultiDiscreteAction, discrete_actions


class _Recorder(gym.Env):
    """Records the actions it receives; any action space."""

    observation_space = spaces.Discrete(1)

    def __init__(self, action_space):
        self.action_space = action_space
        self.received = []

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return 0, {}

    def step(self, action):
        self.received.append(action)
        return 0, 0.0, False, False, {}


nvecs = st.lists(st.integers(1, 6), min_size=1, max_size=4)


@settings(max_examples=60, deadline=None)
@given(nvecs, st.data())
def test_multidiscrete_flattening_round_trips(nvec, data):
    start = data.draw(st.lists(st.integers(-3, 3), min_size=len(nvec), max_size=len(nvec)))
    env = FlattenMultiDiscreteAction(_Recorder(spaces.MultiDiscrete(nvec, start=start)))
    n = int(np.prod(nvec))
    assert env.action_space == spaces.Discrete(n)
    vectors = [env.action(i) for i in range(n)]
    # a bijection onto the MultiDiscrete space, in row-major order (numpy's ravel_multi_index numbering)
    assert all(env.env.action_space.contains(v) for v in vectors)
    assert len({tuple(v) for v in vectors}) == n
    assert [env.reverse_action(v) for v in vectors] == list(range(n))
    assert [tuple(v) for v in vectors] == sorted(tuple(v) for v in vectors)
    i = data.draw(st.integers(0, n - 1))
    env.reset(seed=0)
    env.step(i)
    np.testing.assert_array_equal(env.env.received[-1], vectors[i])


def test_flattening_a_board_is_row_major_and_checks_its_input():
    env = FlattenMultiDiscreteAction(_Recorder(spaces.MultiDiscrete([8, 8])))
    assert env.action(8 * 3 + 5).tolist() == [3, 5]
    for bad in (64, -1, 2.0, True, "3"):
        with pytest.raises(InvalidActionError, match="not an integer in 0 .. 63"):
            env.action(bad)
    with pytest.raises(InvalidActionError, match="is not in"):
        env.reverse_action([8, 0])
    with pytest.raises(ConfigError, match="needs a MultiDiscrete"):
        FlattenMultiDiscreteAction(_Recorder(spaces.Discrete(3)))


def test_box_levels_are_evenly_spaced_from_low_to_high():
    env = DiscretizeBoxAction(_Recorder(spaces.Box(-2.0, 2.0, (1,), np.float32)), 5)
    assert env.action_space == spaces.Discrete(5)
    assert env.values.tolist() == [-2.0, -1.0, 0.0, 1.0, 2.0]
    env.reset(seed=0)
    env.step(3)
    sent = env.env.received[-1]
    assert sent.shape == (1,) and sent.dtype == np.float32 and sent[0] == 1.0
    with pytest.raises(ConfigError, match="action_levels must be an int >= 2"):
        DiscretizeBoxAction(_Recorder(spaces.Box(-1.0, 1.0, (1,))), 1)
    with pytest.raises(ConfigError, match="one element"):
        DiscretizeBoxAction(_Recorder(spaces.Box(-1.0, 1.0, (2,))), 3)
    with pytest.raises(ConfigError, match="finite bounds"):
        DiscretizeBoxAction(_Recorder(spaces.Box(-np.inf, 1.0, (1,))), 3)


def test_discrete_actions_picks_the_wrapper_or_says_why_not():
    plain = _Recorder(spaces.Discrete(3))
    assert discrete_actions(plain) is plain
    assert isinstance(discrete_actions(_Recorder(spaces.MultiDiscrete([2, 3]))), FlattenMultiDiscreteAction)
    assert isinstance(discrete_actions(_Recorder(spaces.Box(0.0, 1.0, ())), box_levels=3), DiscretizeBoxAction)
    with pytest.raises(ConfigError, match="continuous: give a number of action levels"):
        discrete_actions(_Recorder(spaces.Box(0.0, 1.0, (1,))))
    with pytest.raises(ConfigError, match="cannot turn the action space"):
        discrete_actions(_Recorder(spaces.Tuple((spaces.Discrete(2), spaces.Discrete(2)))))


# ---------------------------------------------------------------- encoder: Tuple/Dict of discrete parts

leaf_spaces = st.one_of(
    st.builds(spaces.Discrete, st.integers(1, 9), start=st.integers(-2, 2)),
    st.builds(lambda n: spaces.MultiDiscrete(n), st.lists(st.integers(1, 5), min_size=1, max_size=3)),
    st.builds(spaces.MultiBinary, st.integers(1, 4)),
)


@settings(max_examples=60, deadline=None)
@given(st.lists(leaf_spaces, min_size=1, max_size=4), st.booleans(), st.integers(0, 2**16))
def test_tuple_and_dict_fast_path_equals_the_checked_path(leaves, as_dict, seed):
    space = spaces.Dict({f"k{i}": s for i, s in enumerate(leaves)}) if as_dict else spaces.Tuple(leaves)
    space.seed(seed)
    enc = make_encoder(space)
    assert enc._composite is not None
    for _ in range(5):
        obs = space.sample()
        fast = enc.encode(obs)
        np.testing.assert_array_equal(fast, enc._flatten(obs).astype(enc.dtype))  # the checked reference
        assert fast.dtype == enc.dtype


def test_tuple_fast_path_leaves_bad_observations_to_the_checked_path():
    enc = make_encoder(spaces.Tuple((spaces.Discrete(2), spaces.MultiDiscrete([8, 8]))))
    assert enc.encode((1, np.array([3, 4]))).tolist() == [1, 3, 4]
    assert enc.encode([np.int64(0), [7, 7]]).tolist() == [0, 7, 7]
    assert enc.encode((1.0, np.array([3, 4]))).tolist() == [1, 3, 4]  # integral floats, as for other spaces
    for bad, message in [((2, np.array([0, 0])), r"obs\[0\]: entries \[0\] = \[2\]"),
                         ((0, np.array([0, 8])), r"obs\[1\]: entries \[1\] = \[8\]"),
                         ((0, np.array([0])), r"obs\[1\]: expected shape"),
                         ((0,), "expected a tuple of 2")]:
        with pytest.raises(Exception, match=message):
            enc.encode(bad)


@pytest.mark.parametrize("repeat", [1, 3, 4])
def test_action_repeat_is_the_env_played_repeat_steps_per_action_with_the_rewards_summed(repeat):
    from ibrl.experiment.build import make_env

    wrapped, plain = make_env("Acrobot-v1", action_repeat=repeat), gym.make("Acrobot-v1")
    assert isinstance(wrapped, ActionRepeat) == (repeat > 1)
    actions = np.random.default_rng(repeat).integers(3, size=600)
    obs, _ = wrapped.reset(seed=7)
    ref_obs, _ = plain.reset(seed=7)
    assert np.array_equal(obs, ref_obs)
    env_steps = steps = 0
    for action in actions:
        obs, reward, terminated, truncated, _ = wrapped.step(int(action))
        steps += 1
        ref_reward = 0.0
        for _ in range(repeat):  # the definition: the same action, until the repeat or the episode ends
            ref_obs, r, ref_term, ref_trunc, _ = plain.step(int(action))
            ref_reward += r
            env_steps += 1
            if ref_term or ref_trunc:
                break
        assert np.array_equal(obs, ref_obs) and reward == ref_reward
        assert (terminated, truncated) == (ref_term, ref_trunc)
        if terminated or truncated:
            break
    # the time limit counts env steps (a cut at 500 takes ceil(500 / repeat) steps here); a swing-up ends earlier
    assert (truncated and env_steps == 500) or (terminated and env_steps < 500)
    assert steps == -(-env_steps // repeat)


def test_action_repeat_ends_a_repeat_at_the_episode_end():
    from gymnasium.wrappers import TimeLimit

    env = ActionRepeat(TimeLimit(_Recorder(spaces.Discrete(2)), max_episode_steps=5), 4)
    env.reset()
    assert env.step(1)[3] is False and len(env.unwrapped.received) == 4
    assert env.step(0)[3] is True and env.unwrapped.received == [1, 1, 1, 1, 0]  # cut after one more env step


@pytest.mark.parametrize("bad", [0, -2, 1.5, True, "4"])
def test_a_bad_action_repeat_is_refused_before_the_env_is_built(bad):
    from ibrl.experiment.build import make_env

    with pytest.raises(ConfigError, match="action_repeat must be an integer >= 1"):
        make_env("Acrobot-v1", action_repeat=bad)


def test_action_repeat_is_an_option_of_every_env_on_the_command_line():
    from hydra import compose, initialize_config_module
    from hydra.core.global_hydra import GlobalHydra

    from ibrl.experiment.build import build_env

    GlobalHydra.instance().clear()
    with initialize_config_module("ibrl.conf", version_base="1.3"):
        default = compose("config", overrides=["env=gym", "env.id=Acrobot-v1"])
        cfg = compose("config", overrides=["env=gym", "env.id=Acrobot-v1", "env.action_repeat=4"])
    GlobalHydra.instance().clear()
    assert default.env.action_repeat == 1 and not isinstance(build_env(default.env), ActionRepeat)
    env = build_env(cfg.env)
    assert isinstance(env, ActionRepeat) and env.repeat == 4


def test_action_repeat_keeps_a_counted_flag_raised_on_any_of_its_steps():
    class Bumpy(_Recorder):
        metadata = {"info_counters": {"collisions": "collision"}}

        def step(self, action):
            super().step(action)
            return 0, 1.0, False, False, {"collision": len(self.received) == 2, "other": len(self.received)}

    env = ActionRepeat(Bumpy(spaces.Discrete(2)), 3)
    env.reset()
    _, reward, _, _, info = env.step(1)
    assert reward == 3.0 and info == {"collision": True, "other": 3}  # the flag of step 2, the rest of step 3
    assert env.step(0)[4] == {"collision": False, "other": 6}


def test_a_plugin_env_node_takes_action_repeat_as_every_env_node_does():
    import dataclasses

    from ibrl.experiment.plugins import plugin_env_node
    from ibrl.experiment.schema import env_node

    for node in (plugin_env_node("my/Env-v0"), env_node("gym", None), env_node("acrobot", "Acrobot-v1")):
        defaults = {f.name: f.default for f in dataclasses.fields(node)}
        assert defaults["action_repeat"] == 1 and defaults["_target_"] == "ibrl.experiment.build.make_env"
