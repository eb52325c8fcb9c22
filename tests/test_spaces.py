from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from pbrl_gym import PreferenceEnv, SpaceError
from pbrl_gym.spaces import FeatureEncoder
from tests.helpers import GenericTestEnv


def test_discrete_observations_are_one_hot():
    enc = FeatureEncoder(gym.spaces.Discrete(4, start=1), gym.spaces.Discrete(2))
    assert enc.obs_dim == 4 and enc.act_dim == 2
    np.testing.assert_array_equal(enc.encode_obs(np.array([1, 4])), [[1, 0, 0, 0], [0, 0, 0, 1]])
    np.testing.assert_array_equal(enc.encode_one_obs(3), [0, 0, 1, 0])


def test_dict_observations_are_flattened_like_gymnasium():
    space = gym.spaces.Dict({"b": gym.spaces.Box(-1, 1, (2,)), "a": gym.spaces.Discrete(3)})
    enc = FeatureEncoder(space, gym.spaces.Box(-1, 1, (1,)))
    sample = space.sample()
    single = enc.encode_one_obs(sample)
    np.testing.assert_allclose(single, gym.spaces.flatten(space, sample))
    batch = {k: np.stack([v, v]) for k, v in sample.items()}
    np.testing.assert_allclose(enc.encode_obs(batch), np.stack([single, single]))


@pytest.mark.parametrize(
    "obs_space, act_space, match",
    [
        (
            gym.spaces.MultiDiscrete([2, 3]),
            gym.spaces.Discrete(2),
            "observation space.*MultiDiscrete",
        ),
        (gym.spaces.Box(-1, 1, (2,)), gym.spaces.MultiBinary(3), "action space of Box or Discrete"),
        (gym.spaces.Text(5), gym.spaces.Discrete(2), "observation space.*Text"),
    ],
)
def test_unsupported_spaces_fail_at_construction(obs_space, act_space, match):
    env = GenericTestEnv(observation_space=obs_space, action_space=act_space)
    with pytest.raises(SpaceError, match=match):
        PreferenceEnv(env)


def test_batch_shape_mismatch_is_reported():
    enc = FeatureEncoder(gym.spaces.Box(-1, 1, (3,)), gym.spaces.Box(-1, 1, (2,)))
    with pytest.raises(SpaceError, match=r"shape \(B, 3\).*\(4, 2\)"):
        enc.encode_obs(np.zeros((4, 2)))
    with pytest.raises(SpaceError, match="values in"):
        FeatureEncoder(gym.spaces.Discrete(2), gym.spaces.Discrete(2)).encode_act(np.array([5]))


def test_unbounded_marks_box_dimensions_without_finite_bounds_in_feature_order():
    obs = gym.spaces.Dict(
        {
            "a": gym.spaces.Box(np.array([-np.inf, 0.0]), np.array([1.0, 1.0])),
            "b": gym.spaces.Discrete(3),
            "c": gym.spaces.Box(-np.inf, np.inf, (2,)),
        }
    )
    enc = FeatureEncoder(obs, gym.spaces.Box(-1, 1, (1,)))
    assert enc.unbounded.tolist() == [True, False, False, False, False, True, True, False]
    assert enc.unbounded.shape == (enc.obs_dim + enc.act_dim,)


def test_uint8_images_are_scaled_to_unit_range():
    space = gym.spaces.Box(0, 255, (2, 2, 3), np.uint8)
    enc = FeatureEncoder(space, gym.spaces.Discrete(2))
    img = np.full((2, 2, 3), 255, np.uint8)
    img[0, 0, 0] = 51
    one = enc.encode_one_obs(img)
    assert one.max() == 1.0 and one[0] == pytest.approx(0.2)
    np.testing.assert_array_equal(enc.encode_obs(img[None])[0], one)
    # Bounded features: the reward model leaves their scale as it is.
    assert not enc.unbounded[: enc.obs_dim].any()


def test_single_values_outside_the_space_are_refused():
    enc = FeatureEncoder(gym.spaces.Discrete(3), gym.spaces.Box(-1, 1, (2,)))
    with pytest.raises(SpaceError, match=r"expected a value in Discrete\(3\); got -1"):
        enc.encode_one_obs(-1)
    with pytest.raises(SpaceError, match=r"expected a value in Discrete\(3\); got 3"):
        enc.encode_one_obs(3)
    with pytest.raises(SpaceError, match=r"expected one value of shape \(2,\) .* got \(3,\)"):
        enc.encode_one_act(np.zeros(3))


def test_an_empty_dict_or_tuple_observation_space_is_refused():
    from pbrl_gym.spaces import check_supported

    for space in (gym.spaces.Dict({}), gym.spaces.Tuple(())):
        with pytest.raises(SpaceError, match="needs an observation space of"):
            check_supported(space, gym.spaces.Discrete(2), "PreferenceEnv")


def test_tuple_observations_may_be_lists_and_misshapen_ones_are_named():
    space = gym.spaces.Tuple((gym.spaces.Box(-1, 1, (2,)), gym.spaces.Discrete(3)))
    enc = FeatureEncoder(space, gym.spaces.Discrete(2))
    as_tuple = enc.encode_one_obs((np.array([0.5, -0.5], np.float32), 1))
    np.testing.assert_array_equal(enc.encode_one_obs([np.array([0.5, -0.5], np.float32), 1]),
                                  as_tuple)  # fmt: skip
    with pytest.raises(SpaceError, match="expected values of 2 parts for Tuple.*; got 1 parts"):
        enc.encode_one_obs((np.zeros(2, np.float32),))


def test_dict_observations_missing_a_key_or_given_for_a_box_are_named():
    space = gym.spaces.Dict({"a": gym.spaces.Box(-1, 1, (2,)), "b": gym.spaces.Discrete(3)})
    enc = FeatureEncoder(space, gym.spaces.Discrete(2))
    with pytest.raises(SpaceError, match=r"with the keys \['a', 'b'\].*\['b'\] missing"):
        enc.encode_one_obs({"a": np.zeros(2, np.float32)})
    box = FeatureEncoder(gym.spaces.Box(-1, 1, (2,)), gym.spaces.Discrete(2))
    with pytest.raises(SpaceError, match=r"expected an array for Box.*got a dict with keys"):
        box.encode_one_obs({"a": np.zeros(2)})


def test_discrete_values_must_be_integers():
    enc = FeatureEncoder(gym.spaces.Box(-1, 1, (2,)), gym.spaces.Discrete(3))
    for bad in (2.7, "2", True, np.array([1, 2])):
        with pytest.raises(SpaceError, match="expected an integer value in Discrete"):
            enc.encode_one_act(bad)
    np.testing.assert_array_equal(enc.encode_one_act(np.int64(2)), [0, 0, 1])
    np.testing.assert_array_equal(enc.encode_one_act(np.array(1)), [0, 1, 0])
    np.testing.assert_array_equal(enc.encode_act(np.array([0.0, 2.0])), [[1, 0, 0], [0, 0, 1]])
    with pytest.raises(SpaceError, match="expected integer actions in Discrete.*dtype float64"):
        enc.encode_act(np.array([0.5, 2.0]))
