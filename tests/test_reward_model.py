from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
import torch

from pbrl_gym import ConfigError, RewardModel, RewardModelConfig
from pbrl_gym.reward_model import PairTensors, step_features
from pbrl_gym.spaces import FeatureEncoder

ENC = FeatureEncoder(gym.spaces.Box(-1, 1, (3,), np.float32), gym.spaces.Box(-1, 1, (2,)))


def one_pair(t=5, seed=0):
    rng = np.random.default_rng(seed)
    obs = rng.uniform(-1, 1, (2, 1, t, 3)).astype(np.float32)
    act = rng.uniform(-1, 1, (2, 1, t, 2)).astype(np.float32)
    absorbing = np.zeros((1, t), bool)
    x0 = torch.from_numpy(step_features(obs[0], act[0], absorbing))
    x1 = torch.from_numpy(step_features(obs[1], act[1], absorbing))
    return obs, act, PairTensors(x0, x1, torch.zeros(1))  # segment 0 preferred


def gaps(model, obs, act):
    r0 = model.member_rewards(step_features(obs[0, 0], act[0, 0], np.zeros(5, bool))).sum(1)
    r1 = model.member_rewards(step_features(obs[1, 0], act[1, 0], np.zeros(5, bool))).sum(1)
    return r0 - r1


@pytest.mark.parametrize("eps", [0.05, 0.2])
def test_pmr_trained_to_convergence_keeps_the_bounded_margin(eps):
    obs, act, pair = one_pair()
    cfg = RewardModelConfig(
        margin=eps, lr=3e-3, hidden_sizes=(64, 64), early_stop_accuracy=None, epochs=600
    )
    model = RewardModel(ENC, cfg, seed=0)
    model.train(pair)
    np.testing.assert_allclose(gaps(model, obs, act), math.log((1 - eps) / eps), atol=0.05)


def test_plain_bradley_terry_overshoots_the_pmr_margin():
    obs, act, pair = one_pair()
    cfg = RewardModelConfig(
        margin=0.0, lr=3e-3, hidden_sizes=(64, 64), early_stop_accuracy=None, epochs=600
    )
    model = RewardModel(ENC, cfg, seed=0)
    model.train(pair)
    assert (gaps(model, obs, act) > math.log(0.95 / 0.05) + 2).all()


def test_members_are_independent_and_batched():
    model = RewardModel(ENC, RewardModelConfig(ensemble_size=4, hidden_sizes=(16,)), seed=0)
    assert model.net.weights[0].shape == (4, 3 + 2 + 1, 16)  # one tensor, a member dimension
    x = np.random.default_rng(0).normal(size=(7, 6)).astype(np.float32)
    x[:, -1] = 0.0  # not absorbing
    r = model.member_rewards(x)
    assert r.shape == (4, 7) and not np.allclose(r[0], r[1])
    assert (np.abs(r) <= 2).all()  # tanh outputs in [-1, 1], shifted by the absorbing reward
    mean, std = model.predict(x[:, :3], x[:, 3:5], return_std=True)
    np.testing.assert_allclose(mean, r.mean(0), rtol=1e-6)
    np.testing.assert_allclose(std, r.std(0), rtol=1e-5)


def test_absorbing_state_is_worth_zero():
    model = RewardModel(ENC, seed=1)
    x = np.zeros((1, 6), np.float32)
    x[0, -1] = 1.0
    np.testing.assert_allclose(model.member_rewards(x), 0.0, atol=1e-7)


def test_state_dict_round_trip_and_config_errors():
    obs, act, pair = one_pair()
    a = RewardModel(ENC, RewardModelConfig(epochs=3), seed=0)
    a.train(pair)
    b = RewardModel(ENC, RewardModelConfig(epochs=3), seed=5)
    b.load_state_dict(a.state_dict())
    np.testing.assert_array_equal(gaps(a, obs, act), gaps(b, obs, act))
    with pytest.raises(ConfigError, match="ensemble_size must be >= 1"):
        RewardModelConfig(ensemble_size=0)
    with pytest.raises(ConfigError, match=r"margin must lie in \[0, 0.5\)"):
        RewardModelConfig(margin=0.5)
