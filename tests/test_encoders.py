import gymnasium as gym
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from ibrl.core import ObservationError, make_encoder, mark_global_features


def test_multidiscrete_with_global_features():
    space = mark_global_features(gym.spaces.MultiDiscrete([6, 4, 4, 4]), (0, 1))
    enc = make_encoder(space)
    assert enc.n_features == 4 and enc.discrete and enc.dtype == np.int8
    assert enc.global_features == (0, 1) and enc.feature_levels == (6, 4, 4, 4)
    np.testing.assert_array_equal(enc.encode(np.array([5, 3, 0, 1])), [5, 3, 0, 1])


@pytest.mark.parametrize("obs, message", [
    (np.array([6, 0, 0, 0]), r"entries \[0\] = \[6\] are outside"),
    (np.array([0, -1, 0, 0]), r"entries \[1\] = \[-1\]"),
    (np.array([0, 0, 0]), "expected shape"),
    (np.array([0.5, 0, 0, 0]), "integer codes"),
    ("abc", "shape"),
])
def test_bad_observations_name_the_problem(obs, message):
    enc = make_encoder(gym.spaces.MultiDiscrete([6, 4, 4, 4]))
    with pytest.raises(ObservationError, match=message):
        enc.encode(obs)


def test_discrete_with_start_and_box():
    enc = make_encoder(gym.spaces.Discrete(3, start=5))
    assert enc.encode(6).tolist() == [1]
    with pytest.raises(ObservationError, match="outside"):
        enc.encode(4)
    box = make_encoder(gym.spaces.Box(-1.0, 1.0, (2, 2)))
    assert box.dtype == np.float64 and not box.discrete and box.feature_levels is None
    assert box.encode(np.zeros((2, 2), np.float32)).shape == (4,)
    with pytest.raises(ObservationError, match="outside the space bounds"):
        box.encode(np.full((2, 2), 2.0))
    with pytest.raises(ObservationError, match="NaN"):
        box.encode(np.full((2, 2), np.nan))


def test_dict_and_tuple_flatten_in_order():
    space = gym.spaces.Dict({"b": gym.spaces.Discrete(3), "a": gym.spaces.Box(0, 1, (2,))})
    enc = make_encoder(space)
    out = enc.encode({"a": np.array([0.25, 0.5], np.float32), "b": 2})
    assert out.tolist() == [0.25, 0.5, 2.0]  # gymnasium sorts Dict keys
    with pytest.raises(ObservationError, match="missing key 'b'"):
        enc.encode({"a": np.zeros(2)})
    tup = make_encoder(gym.spaces.Tuple((gym.spaces.Discrete(2), gym.spaces.MultiBinary(3))))
    assert tup.encode((1, np.array([0, 1, 1]))).tolist() == [1, 0, 1, 1]
    with pytest.raises(ObservationError, match=r"obs\[1\]: entries \[0\] = \[2\]"):
        tup.encode((1, np.array([2, 1, 1])))


def test_unsupported_space_is_named():
    with pytest.raises(ObservationError, match="cannot encode observations of space"):
        make_encoder(gym.spaces.Text(5))


@settings(max_examples=60, deadline=None)
@given(st.lists(st.integers(1, 7), min_size=1, max_size=6), st.data())
def test_fuzz_multidiscrete_in_space_round_trips_and_out_of_space_raises(nvec, data):
    space = gym.spaces.MultiDiscrete(nvec)
    enc = make_encoder(space)
    obs = np.array([data.draw(st.integers(-3, n + 3)) for n in nvec])
    inside = bool(np.all((obs >= 0) & (obs < np.array(nvec))))
    if inside:
        np.testing.assert_array_equal(enc.encode(obs), obs)
        assert space.contains(obs.astype(space.dtype))
    else:
        with pytest.raises(ObservationError):
            enc.encode(obs)


@pytest.mark.parametrize("start", [0, -3, 5])
def test_a_discrete_code_is_one_shared_read_only_array(start, tmp_path):
    """The Discrete fast path hands out one cached array per code: equal to the general path's, and not writable."""
    import copy

    from ibrl.core.persistence import load_state, save_state

    space = gym.spaces.Discrete(6, start=start)
    encoder = make_encoder(space)
    for obs in range(start, start + 6):
        features = encoder.encode(obs)
        general = encoder.encode(np.int64(obs))  # a numpy int takes the general path
        assert features.dtype == general.dtype and features.tolist() == general.tolist() == [obs - start]
        assert encoder.encode(obs) is features
        with pytest.raises(ValueError):
            features[0] = 1
    with pytest.raises(ObservationError):
        encoder.encode(start + 6)
    # the cache is not state: a copy and a state file start without it and encode the same
    save_state(tmp_path / "enc.state", encoder, kind="test", root="encoder")
    for back in (copy.deepcopy(encoder), load_state(tmp_path / "enc.state", kind="test")[0]):
        assert back._codes == {}
        assert back.encode(start + 2).tolist() == [2]
