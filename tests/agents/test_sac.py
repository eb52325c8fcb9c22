from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from agents.common.networks import TanhGaussianActor
from agents.sac import SAC, SACConfig, critic_loss
from pbrl_gym.errors import ConfigError

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def test_tanh_gaussian_log_prob_matches_density():
    # 1-D: compare log pi(a) with a numerical change of variables of the Normal.
    actor = TanhGaussianActor(2, 1, (8,))
    obs = torch.zeros(4, 2)
    a, logp, _ = actor(obs, torch.Generator().manual_seed(0))
    mu, log_std = actor.net(obs).chunk(2, -1)
    lo, hi = actor.log_std_bounds
    std = (lo + 0.5 * (hi - lo) * (torch.tanh(log_std) + 1)).exp()
    pre = torch.atanh(a.clamp(-0.999999, 0.999999))
    normal = torch.distributions.Normal(mu, std).log_prob(pre)
    expected = (normal - torch.log(1 - a.pow(2) + 1e-12)).squeeze(-1)
    torch.testing.assert_close(logp, expected, atol=1e-3, rtol=1e-3)


def test_critic_target_terminal():
    sac = SAC(3, 1, SACConfig(hidden_sizes=(8,)), seed=0)
    b = {"obs": torch.zeros(4, 3), "act": torch.zeros(4, 1), "reward": torch.full((4,), 2.0),
         "next_obs": torch.zeros(4, 3), "terminated": torch.ones(4)}  # fmt: skip
    _, info = critic_loss(b, sac.nets, sac.cfg, torch.tensor(0.1), sac.generator)
    assert info["target_mean"] == pytest.approx(2.0)


def test_temperature_moves_towards_target_entropy():
    sac = SAC(3, 1, SACConfig(hidden_sizes=(8,), target_entropy=-10.0), seed=0)
    b = {"obs": torch.randn(16, 3), "act": torch.zeros(16, 1), "reward": torch.zeros(16),
         "next_obs": torch.randn(16, 3), "terminated": torch.zeros(16)}  # fmt: skip
    for _ in range(20):
        info = sac.update(b)
    assert info["alpha"] < 0.1  # entropy far above a -10 target: alpha decreases


def test_act_deterministic_and_bounds():
    sac = SAC(3, 2, SACConfig(hidden_sizes=(8,)), seed=0)
    o = np.zeros(3, np.float32)
    assert np.array_equal(sac.act(o, deterministic=True), sac.act(o, deterministic=True))
    assert np.all(np.abs(sac.act(np.zeros((5, 3), np.float32))) <= 1)


def test_config():
    with pytest.raises(ConfigError, match="init_temperature=0"):
        SACConfig(init_temperature=0)
    assert SACConfig().paper_scale().batch_size == 1024
    assert math.isclose(SACConfig().init_temperature, 0.1)
