from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch

from agents.common.noise import ColoredNoise, colored_noise
from agents.td3 import TD3, TD3Config
from pbrl_gym.errors import ConfigError


def _lag1(x: np.ndarray) -> float:
    """Mean lag-1 autocorrelation over the channels of ``x (channels, n)``."""
    x = x - x.mean(-1, keepdims=True)
    return float(np.mean((x[:, 1:] * x[:, :-1]).mean(-1) / x.var(-1)))


def _spectral_slope(x: np.ndarray) -> float:
    """Least-squares slope of log power against log frequency (zero frequency dropped)."""
    power = (np.abs(np.fft.rfft(x, axis=-1)) ** 2).mean(0)[1:]
    freqs = np.fft.rfftfreq(x.shape[-1])[1:]
    return float(np.polyfit(np.log(freqs), np.log(power), 1)[0])


@pytest.mark.parametrize("exponent", [0.0, 1.0, 2.0])
def test_colored_noise_has_unit_variance_and_the_requested_spectrum(exponent):
    x = colored_noise(exponent, (200, 1024), np.random.default_rng(0))
    assert x.shape == (200, 1024)
    np.testing.assert_allclose(x.std(-1), 1.0, rtol=1e-9)
    np.testing.assert_allclose(x.mean(-1), 0.0, atol=1e-9)
    assert _spectral_slope(x) == pytest.approx(-exponent, abs=0.1)


def test_pink_noise_is_correlated_in_time_and_white_is_not():
    rng = np.random.default_rng(1)
    white, pink, red = (colored_noise(e, (100, 1000), rng) for e in (0.0, 1.0, 2.0))
    assert abs(_lag1(white)) < 0.02
    assert 0.4 < _lag1(pink) < _lag1(red)


def test_stream_std_reset_and_resume():
    noise = ColoredNoise(3, std=0.3, exponent=1.0, seq_len=50, rng=np.random.default_rng(2))
    steps = np.stack([noise.sample() for _ in range(50 * 400)])  # 400 sequences
    assert steps.shape == (20_000, 3)
    np.testing.assert_allclose(steps.std(0), 0.3, rtol=0.05)
    # A checkpoint mid-sequence resumes the same stream.
    for _ in range(7):
        noise.sample()
    state, rng_state = noise.state_dict(), noise.rng.bit_generator.state
    ahead = [noise.sample() for _ in range(60)]  # crosses into a new sequence
    noise.rng.bit_generator.state = rng_state
    noise.load_state_dict(state)
    np.testing.assert_array_equal(np.stack(ahead), np.stack([noise.sample() for _ in range(60)]))
    # reset() abandons the current sequence.
    a = ColoredNoise(1, 1.0, 1.0, 50, np.random.default_rng(3))
    b = ColoredNoise(1, 1.0, 1.0, 50, np.random.default_rng(3))
    a.sample(), b.sample()
    b.reset()
    assert not np.array_equal(a.sample(), b.sample())


def test_noise_errors():
    rng = np.random.default_rng(0)
    with pytest.raises(ConfigError, match="std > 0, got 0"):
        ColoredNoise(1, 0.0, 1.0, 10, rng)
    with pytest.raises(ConfigError, match="exponent >= 0, got -1"):
        ColoredNoise(1, 1.0, -1.0, 10, rng)
    with pytest.raises(ConfigError, match="seq_len >= 2, got 1"):
        ColoredNoise(1, 1.0, 1.0, 1, rng)
    with pytest.raises(ConfigError, match="noise_exponent=-0.5"):
        TD3Config(noise_exponent=-0.5)


def _executed_noise(cfg: TD3Config, steps: int, episode: int | None = None) -> np.ndarray:
    """Exploration noise TD3 adds at a fixed observation (``act - pi(s)``), one row per step."""
    torch.manual_seed(0)
    td3 = TD3(2, 1, cfg, seed=0)
    o = np.zeros(2, np.float32)
    mean = td3.act(o, deterministic=True)
    out = []
    for t in range(steps):
        if episode is not None and t % episode == 0:
            td3.begin_episode()
        out.append(td3.act(o) - mean)
    return np.stack(out)[:, 0]


def test_td3_explores_with_white_noise_by_default_and_pink_on_request():
    # Small std so that clipping to [-1, 1] does not distort the measured noise.
    pink = _executed_noise(
        TD3Config(hidden_sizes=(8,), exploration_noise=0.05, noise_exponent=1.0), 4000, 1000
    )
    white = _executed_noise(TD3Config(hidden_sizes=(8,), exploration_noise=0.05), 4000)
    assert TD3Config().noise_exponent == 0.0
    assert pink.std() == pytest.approx(0.05, rel=0.15)
    assert white.std() == pytest.approx(0.05, rel=0.1)
    assert _lag1(pink[None]) > 0.4 and abs(_lag1(white[None])) < 0.1


def test_pretrain_noise_rescales_the_same_draws_while_pretraining_only():
    cfg = TD3Config(hidden_sizes=(8,), exploration_noise=0.05, pretrain_noise=0.2)
    o = np.zeros(2, np.float32)
    a, b = TD3(2, 1, cfg, seed=0), TD3(2, 1, cfg, seed=0)
    mean = a.act(o, deterministic=True)
    pre = np.stack([a.act(o, pretraining=True) - mean for _ in range(4000)])[:, 0]
    after = np.stack([b.act(o) - mean for _ in range(4000)])[:, 0]
    assert pre.std() == pytest.approx(0.2, rel=0.1) and after.std() == pytest.approx(0.05, rel=0.1)
    inside = np.abs(pre) < 0.9  # clipping to [-1, 1] aside, the draws are the same, x4
    np.testing.assert_allclose(pre[inside], 4.0 * after[inside], rtol=1e-4, atol=1e-6)
    assert a.policy_std == 0.05  # STAR's Gaussian view keeps exploration_noise
    # unset, pre-training explores like the rest of the run
    plain = [TD3(2, 1, TD3Config(hidden_sizes=(8,), exploration_noise=0.05), seed=0) for _ in "ab"]
    np.testing.assert_array_equal(
        np.stack([plain[0].act(o, pretraining=True) for _ in range(50)]),
        np.stack([plain[1].act(o) for _ in range(50)]),
    )
    with pytest.raises(ConfigError, match="pretrain_noise=0.0: expected > 0"):
        TD3Config(pretrain_noise=0.0)


def test_final_noise_rescales_the_same_draws_once_the_labels_are_spent():
    cfg = TD3Config(hidden_sizes=(8,), exploration_noise=0.2, pretrain_noise=0.1, final_noise=0.05)
    o = np.zeros(2, np.float32)
    a, b = TD3(2, 1, cfg, seed=0), TD3(2, 1, cfg, seed=0)
    mean = a.act(o, deterministic=True)
    late = np.stack([a.act(o, labels_spent=True) - mean for _ in range(4000)])[:, 0]
    before = np.stack([b.act(o) - mean for _ in range(4000)])[:, 0]
    assert late.std() == pytest.approx(0.05, rel=0.1) and before.std() == pytest.approx(
        0.2, rel=0.1
    )
    inside = np.abs(before) < 0.9  # clipping aside, the same draws at a quarter of the scale
    np.testing.assert_allclose(late[inside], 0.25 * before[inside], rtol=1e-4, atol=1e-6)
    assert a.policy_std == 0.2  # STAR's Gaussian view keeps exploration_noise
    assert a.act(o, deterministic=True, labels_spent=True) == pytest.approx(mean)
    # unset, the flag changes nothing
    plain = [TD3(2, 1, TD3Config(hidden_sizes=(8,)), seed=0) for _ in "ab"]
    np.testing.assert_array_equal(
        np.stack([plain[0].act(o, labels_spent=True) for _ in range(50)]),
        np.stack([plain[1].act(o) for _ in range(50)]),
    )
    with pytest.raises(ConfigError, match="final_noise=-0.1: expected > 0"):
        TD3Config(final_noise=-0.1)


def test_td3_noise_stream_survives_a_checkpoint():
    cfg = TD3Config(hidden_sizes=(8,), noise_exponent=1.0)
    o = np.zeros(3, np.float32)
    t1 = TD3(3, 2, cfg, seed=4)
    for _ in range(10):
        t1.act(o)
    t2 = TD3(3, 2, cfg, seed=5)
    t2.load_state_dict(t1.state_dict())
    np.testing.assert_array_equal(
        np.stack([t1.act(o) for _ in range(20)]), np.stack([t2.act(o) for _ in range(20)])
    )


def _agent(env):
    from agents.base import AgentConfig, OffPolicyAgent

    cfg = AgentConfig(learned_reward=False).scaled((8,), 8, seed_steps=10, pretrain_steps=0)
    cfg = replace(cfg, td3=replace(cfg.td3, noise_exponent=1.0))
    return OffPolicyAgent(env, cfg, seed=0)


def test_noise_sequences_last_one_episode():
    import gymnasium as gym

    from tests.helpers import LineWorld

    pendulum = _agent(gym.make("Pendulum-v1")).learn(20)
    assert pendulum.backbone.noise.seq_len == 200  # the registered episode limit
    # LineWorld has no registered limit: 1000 until an episode ends, then the longest one seen.
    line = _agent(LineWorld(two_sided=True, continuous=True))
    line.learn(5)
    assert line.backbone.noise.seq_len == 1000
    line.learn(200)
    assert line.longest_episode == 30 and line.backbone.noise.seq_len == 30
