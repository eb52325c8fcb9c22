from __future__ import annotations

import re
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch

import pbrl_gym.inference as inference
from pbrl_gym import ConfigError, PreferenceConfig, PreferenceEnv, PreferenceVectorEnv, RewardModel
from pbrl_gym.inference import EnsembleInference
from pbrl_gym.reward_model import step_features
from pbrl_gym.spaces import FeatureEncoder

BOX = FeatureEncoder(gym.spaces.Box(-np.inf, np.inf, (5,), np.float32), gym.spaces.Box(-1, 1, (2,)))
DISCRETE = FeatureEncoder(gym.spaces.Discrete(4), gym.spaces.Discrete(3))


def scrambled(model: RewardModel, seed: int) -> RewardModel:
    """Give ``model`` random weights and input statistics, as training would (public API only)."""
    rng = np.random.default_rng(seed)
    state = model.state_dict()
    state["net"] = {
        k: v + torch.from_numpy(rng.normal(0, 0.2, v.shape).astype(np.float32))
        for k, v in state["net"].items()
    }
    d = model.in_dim
    state["input_mean"] = np.append(rng.normal(0, 2, d - 1), 0).astype(np.float32)
    state["input_std"] = np.append(rng.uniform(0.1, 3, d - 1), 1).astype(np.float32)
    model.load_state_dict(state)
    return model


def reference(model: RewardModel, obs_feat: np.ndarray, act_feat: np.ndarray) -> np.ndarray:
    """Ensemble mean of the torch model for non-absorbing rows."""
    x = step_features(obs_feat, act_feat, np.zeros(len(obs_feat), bool))
    return model.reference_member_rewards(x).mean(0)


CASES = [
    (BOX, PreferenceConfig()),
    (BOX, PreferenceConfig(ensemble_size=1, reward_hidden_sizes=(32, 16), action_inputs=False)),
    (BOX, PreferenceConfig(ensemble_size=5, reward_hidden_sizes=(8,))),
    (DISCRETE, PreferenceConfig(ensemble_size=2, reward_hidden_sizes=(16, 16, 16, 16))),
]


@pytest.mark.parametrize(("enc", "cfg"), CASES)
def test_fast_paths_equal_the_torch_model(enc, cfg):
    model = scrambled(RewardModel(enc, cfg, seed=0), seed=1)
    obs = enc.observation_space
    # Seeded draws: with the scrambled weights, the float32 rounding of different summation
    # orders (BLAS, torch, numba) can pass 1e-5 for rare inputs (the mean reward by up to 2e-5
    # in 300 unseeded draws, one member's by up to 5e-5); these fixed inputs are typical.
    obs.seed(0)
    enc.action_space.seed(0)
    rng = np.random.default_rng(2)
    o_raw = np.stack([obs.sample() for _ in range(37)]) * (3.0 if enc is BOX else 1)
    a_raw = np.stack([enc.action_space.sample() for _ in range(37)])
    o, a = enc.encode_obs(o_raw), enc.encode_act(a_raw)
    ref = reference(model, o, a)
    assert np.abs(ref).max() > 1e-2  # the comparison is not between near-zero outputs
    np.testing.assert_allclose(model.predict(o_raw, a_raw), ref, atol=1e-5)
    np.testing.assert_allclose(model.relabel(o_raw, a_raw, chunk_size=8), ref, atol=1e-5)
    one = [model.step_reward(o[i], a[i]) for i in range(len(o))]
    np.testing.assert_allclose(one, ref, atol=1e-5)
    np.testing.assert_allclose(model.predict(o_raw[:1], a_raw[:1]), ref[:1], atol=1e-5)
    x = step_features(o, a, rng.random(len(o)) < 0.3)  # with absorbing rows
    np.testing.assert_allclose(
        model.member_rewards(x), model.reference_member_rewards(x), atol=1e-5
    )
    mean, std = model.predict(o_raw, a_raw, return_std=True)
    ref_std = model.reference_member_rewards(step_features(o, a, np.zeros(37, bool))).std(0)
    np.testing.assert_allclose(std, ref_std, atol=1e-5)


def test_absorbing_rows_are_worth_zero():
    model = scrambled(RewardModel(BOX, seed=0), seed=3)
    x = step_features(np.ones((2, 5)), np.ones((2, 2)), np.array([True, True]))
    np.testing.assert_array_equal(model.member_rewards(x), np.zeros((3, 2), np.float32))


def test_numpy_fallback_gives_the_compiled_kernels_reward(monkeypatch):
    model = scrambled(RewardModel(BOX, seed=0), seed=4)
    o = np.linspace(-2, 2, 5, dtype=np.float32)
    a = np.array([0.3, -0.7], np.float32)
    fast = model.step_reward(o, a)
    monkeypatch.setattr(inference, "HAVE_NUMBA", False)
    assert model.step_reward(o, a) == pytest.approx(fast, abs=1e-6)
    assert fast == pytest.approx(float(reference(model, o[None], a[None])[0]), abs=1e-5)


def test_layers_that_do_not_chain_are_rejected():
    w = [np.zeros((2, 4, 8)), np.zeros((2, 7, 1))]
    b = [np.zeros((2, 1, 8)), np.zeros((2, 1, 1))]
    with pytest.raises(ConfigError, match=r"layer 1 has weights \(2, 7, 1\).*fan_in is the prev"):
        EnsembleInference(w, b, np.zeros(4), np.ones(4), np.ones(4))
    w = [np.zeros((2, 4, 8)), np.zeros((2, 8, 2))]
    b = [np.zeros((2, 1, 8)), np.zeros((2, 1, 2))]
    with pytest.raises(ConfigError, match=r"last layer must have 1 output; got \(2, 8, 2\)"):
        EnsembleInference(w, b, np.zeros(4), np.ones(4), np.ones(4))


def test_env_and_vector_env_rewards_equal_the_torch_model():
    env = PreferenceEnv(gym.make("Pendulum-v1"), seed=0)
    scrambled(env.reward_model, seed=5)
    venv = PreferenceVectorEnv(gym.make_vec("Pendulum-v1", num_envs=3), seed=0)
    venv.reward_model.load_state_dict(env.reward_model.state_dict())
    enc = env.reward_model.encoder
    obs, _ = env.reset(seed=0)
    vobs, _ = venv.reset(seed=0)
    rng = np.random.default_rng(0)
    got, want, vgot, vwant = [], [], [], []
    for _ in range(40):
        a = rng.uniform(-2, 2, (3, 1)).astype(np.float32)
        want.append(reference(env.reward_model, enc.encode_obs(obs[None]), enc.encode_act(a[:1])))
        obs, r, *_ = env.step(a[0])
        got.append(r)
        vwant.append(reference(venv.reward_model, enc.encode_obs(vobs), enc.encode_act(a)))
        vobs, vr, *_ = venv.step(a)
        vgot.append(vr)
    assert all(type(r) is float for r in got)
    np.testing.assert_allclose(got, np.concatenate(want), atol=1e-5)
    np.testing.assert_allclose(np.stack(vgot), np.stack(vwant), atol=1e-5)
    np.testing.assert_allclose(np.stack(vgot)[:, 0], got, atol=1e-5)  # sub-env 0 == single env


def test_the_speed_page_example_runs():
    page = (Path(__file__).resolve().parents[1] / "docs" / "speed.md").read_text()
    code = re.search(r"```python\n(.*?)```", page, re.S).group(1)
    exec(compile(code, "docs/speed.md", "exec"), {})
