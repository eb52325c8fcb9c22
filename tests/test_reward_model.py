from __future__ import annotations

import math
import warnings

import gymnasium as gym
import numpy as np
import pytest
import torch

from pbrl_gym import ConfigError, FeedbackError, PbRLError, PreferenceConfig, RewardModel
from pbrl_gym.errors import NonFiniteError
from pbrl_gym.reward_model import step_features
from pbrl_gym.spaces import FeatureEncoder
from tests.helpers import feature_pairs

ENC = FeatureEncoder(gym.spaces.Box(-1, 1, (3,), np.float32), gym.spaces.Box(-1, 1, (2,)))


def one_pair(t=5, seed=0):
    rng = np.random.default_rng(seed)
    obs = rng.uniform(-1, 1, (2, 1, t, 3)).astype(np.float32)
    act = rng.uniform(-1, 1, (2, 1, t, 2)).astype(np.float32)
    absorbing = np.zeros((1, t), bool)
    x0 = torch.from_numpy(step_features(obs[0], act[0], absorbing))
    x1 = torch.from_numpy(step_features(obs[1], act[1], absorbing))
    return obs, act, feature_pairs(x0, x1, torch.zeros(1))  # segment 0 preferred


def gaps(model, obs, act):
    r0 = model.member_rewards(step_features(obs[0, 0], act[0, 0], np.zeros(5, bool))).sum(1)
    r1 = model.member_rewards(step_features(obs[1, 0], act[1, 0], np.zeros(5, bool))).sum(1)
    return r0 - r1


@pytest.mark.parametrize("eps", [0.05, 0.2])
def test_pmr_trained_to_convergence_keeps_the_bounded_margin(eps):
    obs, act, pair = one_pair()
    cfg = PreferenceConfig(
        margin=eps,
        reward_lr=3e-3,
        reward_hidden_sizes=(64, 64),
        early_stop_accuracy=None,
        reward_updates=600,
    )
    model = RewardModel(ENC, cfg, seed=0)
    model.train(pair)
    np.testing.assert_allclose(gaps(model, obs, act), math.log((1 - eps) / eps), atol=0.05)


def test_plain_bradley_terry_overshoots_the_pmr_margin():
    obs, act, pair = one_pair()
    cfg = PreferenceConfig(
        margin=0.0,
        reward_lr=3e-3,
        reward_hidden_sizes=(64, 64),
        early_stop_accuracy=None,
        reward_updates=600,
    )
    model = RewardModel(ENC, cfg, seed=0)
    model.train(pair)
    assert (gaps(model, obs, act) > math.log(0.95 / 0.05) + 2).all()


def test_members_are_independent_and_batched():
    model = RewardModel(ENC, PreferenceConfig(ensemble_size=4, reward_hidden_sizes=(16,)), seed=0)
    assert model.net.weights[0].shape == (4, 3 + 2 + 1, 16)  # one tensor, a member dimension
    x = np.random.default_rng(0).normal(size=(7, 6)).astype(np.float32)
    x[:, -1] = 0.0  # not absorbing
    r = model.member_rewards(x)
    assert r.shape == (4, 7) and not np.allclose(r[0], r[1])
    raw = r + model.absorbing_reward[:, None]  # tanh outputs, before the absorbing shift
    assert (np.abs(raw) <= 1).all() and not np.allclose(raw, r)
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
    a = RewardModel(ENC, PreferenceConfig(reward_updates=3), seed=0)
    a.train(pair)
    b = RewardModel(ENC, PreferenceConfig(reward_updates=3), seed=5)
    b.load_state_dict(a.state_dict())
    np.testing.assert_array_equal(gaps(a, obs, act), gaps(b, obs, act))
    with pytest.raises(ConfigError, match="ensemble_size: expected an int >= 1; got 0"):
        PreferenceConfig(ensemble_size=0)
    with pytest.raises(ConfigError, match=r"margin: expected \[0, 0.5\); got 0.5"):
        PreferenceConfig(margin=0.5)
    with pytest.raises(
        ConfigError, match=r"early_stop_accuracy: expected None or \(0, 1\]; got 1.5"
    ):
        PreferenceConfig(early_stop_accuracy=1.5)


WIDE = FeatureEncoder(
    gym.spaces.Box(-np.inf, np.inf, (3,), np.float32), gym.spaces.Box(-1, 1, (2,))
)


def scaled_steps(rng, shape):
    """Steps whose reward is feature 0 (std 0.01), next to two distractors of std 30."""
    obs = rng.normal(size=(*shape, 3)).astype(np.float32) * np.float32([0.01, 30.0, 30.0])
    act = rng.uniform(-1, 1, (*shape, 2)).astype(np.float32)
    return obs, act


def scaled_pairs(n=60, t=10, seed=0):
    rng = np.random.default_rng(seed)
    (o0, a0), (o1, a1) = scaled_steps(rng, (n, t)), scaled_steps(rng, (n, t))
    absorbing = np.zeros((n, t), bool)
    absorbing[:5, 7:] = True  # a few terminated segments, padded
    o0[absorbing], a0[absorbing] = 0.0, 0.0
    labels = (o1[..., 0].sum(1) > o0[..., 0].sum(1)).astype(np.float32)
    x0 = torch.from_numpy(step_features(o0, a0, absorbing))
    x1 = torch.from_numpy(step_features(o1, a1, np.zeros((n, t), bool)))
    return feature_pairs(x0, x1, torch.from_numpy(labels))


@pytest.mark.parametrize("normalize", [True, False])
def test_inputs_on_very_different_scales_need_normalisation(normalize):
    cfg = PreferenceConfig(reward_hidden_sizes=(64, 64), normalize_inputs=normalize)
    model = RewardModel(WIDE, cfg, seed=0)
    model.train(scaled_pairs())
    obs, act = scaled_steps(np.random.default_rng(1), (2000,))
    corr = np.corrcoef(model.predict(obs, act), obs[:, 0])[0, 1]
    if normalize:
        assert corr > 0.8
    else:  # the distractors dominate the raw-feature network
        assert corr < 0.5


def test_normalisation_statistics_and_the_folded_fast_path():
    pairs = scaled_pairs()
    model = RewardModel(WIDE, PreferenceConfig(reward_hidden_sizes=(32,), reward_updates=2), seed=0)
    model.train(pairs)
    x = torch.from_numpy(np.concatenate(pairs.features())).reshape(-1, 6)
    x = x[x[:, -1] == 0]
    # The unbounded observation features are standardised; feature 0's std 0.0099 is floored.
    np.testing.assert_allclose(model.input_mean[:3], x[:, :3].mean(0), rtol=1e-4, atol=1e-6)
    floored = np.maximum(x[:, :3].std(0).numpy(), 1e-2)
    np.testing.assert_allclose(model.input_std[:3], floored, rtol=1e-4)
    # The actions in [-1, 1] and the absorbing flag are left as they are.
    assert (model.input_mean[3:] == 0.0).all() and (model.input_std[3:] == 1.0).all()
    obs, act = scaled_steps(np.random.default_rng(2), (300,))
    # predict() folds the statistics into the first layer; relabel() normalises explicitly.
    np.testing.assert_allclose(model.predict(obs, act), model.relabel(obs, act), atol=1e-4)
    absorbing = np.zeros((1, 6), np.float32)
    absorbing[0, -1] = 1.0
    np.testing.assert_allclose(model.member_rewards(absorbing), 0.0, atol=1e-6)
    # Absorbing steps keep zero normalised features on both paths.
    x0, x1 = (torch.from_numpy(x) for x in pairs.features())
    n, t, d = x0.shape
    with torch.no_grad():
        r0 = model._forward(x0.reshape(n * t, d)).reshape(-1, n, t).sum(-1)
        r1 = model._forward(x1.reshape(n * t, d)).reshape(-1, n, t).sum(-1)
        zero_absorbing = torch.zeros(1, d)
        zero_absorbing[0, -1] = 1.0
        assert torch.allclose(model._forward(x0[0, 7:]), model.net(zero_absorbing))
    p = model.pair_probabilities(x0.numpy(), x1.numpy())
    np.testing.assert_allclose(p, torch.sigmoid(r1 - r0).numpy(), atol=1e-4)
    state = model.state_dict()
    restored = RewardModel(WIDE, PreferenceConfig(reward_hidden_sizes=(32,)), seed=3)
    restored.load_state_dict(state)
    np.testing.assert_array_equal(restored.predict(obs, act), model.predict(obs, act))


def test_state_only_reward_ignores_the_action_on_both_paths():
    # Labels that depend on the action alone: r(s, a) can learn their rule, r(s) cannot.
    rng = np.random.default_rng(0)
    n, t = 64, 6
    obs = rng.uniform(-1, 1, (2, n, t, 3)).astype(np.float32)
    act = rng.uniform(-1, 1, (2, n, t, 2)).astype(np.float32)
    labels = (act[1, ..., 0].sum(1) > act[0, ..., 0].sum(1)).astype(np.float32)
    absorbing = np.zeros((n, t), bool)
    pairs = feature_pairs(
        torch.from_numpy(step_features(obs[0], act[0], absorbing)),
        torch.from_numpy(step_features(obs[1], act[1], absorbing)),
        torch.from_numpy(labels),
    )
    for action_inputs in (True, False):
        cfg = PreferenceConfig(reward_hidden_sizes=(32, 32), early_stop_accuracy=None,
                               reward_updates=150,
                                reward_lr=3e-3, action_inputs=action_inputs)  # fmt: skip
        model = RewardModel(ENC, cfg, seed=0)
        model.train(pairs)
        o = rng.uniform(-1, 1, (50, 3)).astype(np.float32)
        a, b = rng.uniform(-1, 1, (2, 50, 2)).astype(np.float32)
        # The fast NumPy path (folded normalisation) and the torch path agree.
        np.testing.assert_allclose(model.predict(o, a), model.relabel(o, a), atol=1e-5)
        np.testing.assert_allclose(model.predict(o[:1], a[:1]), model.relabel(o[:1], a[:1]),
                                   atol=1e-5)  # fmt: skip
        moved = np.abs(model.predict(o, a) - model.predict(o, b)).max()
        if action_inputs:  # it learned the labels' rule: reward rises with action 0
            assert np.corrcoef(model.predict(o, a), a[:, 0])[0, 1] > 0.5
        else:
            assert moved == 0.0


def test_action_inputs_must_be_a_bool():
    with pytest.raises(ConfigError, match="action_inputs: expected a bool"):
        PreferenceConfig(action_inputs="no")


def spike_pairs(n=64, t=5, seed=0):
    """Pairs told apart by one step only: the preferred segment has feature 0 = 1 at step 0."""
    rng = np.random.default_rng(seed)
    obs = rng.uniform(-0.1, 0.1, (2, n, t, 3)).astype(np.float32)
    labels = rng.integers(0, 2, n).astype(np.float32)
    winner = labels.astype(int)  # label 1: segment 1 preferred
    obs[winner, np.arange(n), 0, 0] = 1.0
    act = np.zeros((2, n, t, 2), np.float32)
    absorbing = np.zeros((n, t), bool)
    return feature_pairs(
        torch.from_numpy(step_features(obs[0], act[0], absorbing)),
        torch.from_numpy(step_features(obs[1], act[1], absorbing)),
        torch.from_numpy(labels),
    )


def test_temporal_cropping_hides_steps_outside_the_window():
    pairs = spike_pairs()
    cfg = dict(
        reward_hidden_sizes=(32, 32), early_stop_accuracy=None, reward_updates=150, reward_lr=3e-3
    )
    whole = RewardModel(ENC, PreferenceConfig(**cfg), seed=0).train(pairs)
    # A 1-step window of 5 sees the deciding step in one crop of five: the labels look random.
    cropped = RewardModel(ENC, PreferenceConfig(**cfg, crop_steps=4), seed=0).train(pairs)
    assert whole["accuracy"] == 1.0
    assert cropped["accuracy"] < 0.8
    # 4-step windows (crop 1) hold the deciding step in one crop of two: it learns the rule.
    mild = RewardModel(ENC, PreferenceConfig(**cfg, crop_steps=1), seed=0)
    mild.train(pairs)
    spike = np.zeros((1, 3), np.float32)
    spike[0, 0] = 1.0
    assert mild.predict(spike, np.zeros((1, 2))) > mild.predict(np.zeros((1, 3)), np.zeros((1, 2)))
    with pytest.raises(ConfigError, match="crop_steps=5 leaves nothing of segments of 5 steps"):
        RewardModel(ENC, PreferenceConfig(crop_steps=5)).train(pairs)


def test_pseudo_labels_sharpen_the_confident_unlabelled_pairs():
    rng = np.random.default_rng(0)
    n, u, t = 16, 256, 5
    obs = rng.uniform(-1, 1, (2, n + u, t, 3)).astype(np.float32)
    act = np.zeros((2, n + u, t, 2), np.float32)
    x0, x1 = (torch.from_numpy(step_features(o, a, np.zeros((n + u, t), bool)))
              for o, a in zip(obs, act, strict=True))  # fmt: skip
    labels = torch.from_numpy((obs[1, :n, :, 0].sum(1) > obs[0, :n, :, 0].sum(1)).astype("f4"))
    pairs = feature_pairs(x0[:n], x1[:n], labels)
    unlabelled = (x0[n:], x1[n:])

    def fit(weight):
        cfg = PreferenceConfig(
            reward_hidden_sizes=(32, 32), early_stop_accuracy=None, reward_updates=100,
            reward_lr=3e-3,
            pseudo_label_threshold=0.9, pseudo_label_weight=weight,
        )  # fmt: skip
        model = RewardModel(ENC, cfg, seed=0)
        info = model.train(pairs, unlabelled=unlabelled)
        p = model.pair_probabilities(x0[n:].numpy(), x1[n:].numpy())
        return info, float(np.abs(np.log(p / (1 - p))).mean())

    off, plain = fit(0.0)  # same batches and draws, the pseudo-label term weighted 0
    info, semi = fit(1.0)
    assert 0.0 < info["pseudo_labelled"] <= 1.0 and off["pseudo_labelled"] > 0.0
    # Trained toward its own confident answers, the model is surer on the unlabelled pairs.
    assert semi > plain + 0.2
    model = RewardModel(ENC, PreferenceConfig(pseudo_label_threshold=0.9), seed=0)
    with pytest.raises(ConfigError, match=r"needs unlabelled=\(x0, x1\) segment pairs"):
        model.train(pairs)
    with pytest.raises(FeedbackError, match=r"must be two \(U, 5, 6\) tensors"):
        model.train(pairs, unlabelled=(x0[n:, :4], x1[n:, :4]))


@pytest.mark.parametrize(
    ("field", "value", "match"),
    [
        ("crop_steps", -1, r"crop_steps: expected an int >= 0; got -1"),
        ("crop_steps", 2.5, r"crop_steps: expected an int >= 0; got 2.5"),
        ("pseudo_label_threshold", 0.5, r"pseudo_label_threshold: expected None or \(0.5, 1\)"),
        ("pseudo_label_threshold", 1.0, r"pseudo_label_threshold: expected None or \(0.5, 1\)"),
        ("unlabelled_pairs", 0, "unlabelled_pairs: expected an int >= 1"),
        ("pseudo_label_weight", -1.0, "pseudo_label_weight: expected a finite number >= 0"),
    ],
)
def test_semi_supervised_settings_are_checked(field, value, match):
    with pytest.raises(ConfigError, match=match):
        PreferenceConfig(**{field: value})


def test_training_works_inside_a_no_grad_block():
    obs, act, pair = one_pair()
    model = RewardModel(ENC, PreferenceConfig(reward_hidden_sizes=(8,), reward_updates=2), seed=0)
    with torch.no_grad():  # e.g. an RL library's rollout, during which step() trains the model
        info = model.train(pair)
    assert math.isfinite(info["loss"])


def test_step_on_refuses_a_non_finite_gradient_and_keeps_the_weights():
    model = RewardModel(ENC, PreferenceConfig(ensemble_size=2, reward_hidden_sizes=(8,)), seed=0)
    x = torch.ones(4, ENC.obs_dim + ENC.act_dim + 1)
    x[:, -1] = 0.0
    before = [p.detach().clone() for p in model.net.parameters()]
    with pytest.raises(NonFiniteError, match="expected a finite loss and gradient"):
        model.step_on(model.differentiable_reward(x).sum() * float("nan"))
    assert all(torch.equal(a, b) for a, b in zip(before, model.net.parameters(), strict=True))
    assert model.step_on(model.differentiable_reward(x).sum()) > 0.0
    assert not all(torch.equal(a, b) for a, b in zip(before, model.net.parameters(), strict=True))


def test_pair_probabilities_saturate_without_overflow_on_long_segments():
    model = RewardModel(ENC, PreferenceConfig(ensemble_size=2, reward_hidden_sizes=(8,)), seed=0)
    with torch.no_grad():  # reward tanh(80 x_0) for x_0 > 0, tanh(0.8 x_0) below: about +1 or -0.66
        model.net.weights[0].zero_()
        model.net.weights[0][:, 0, :] = 10.0
        model.net.weights[1].fill_(1.0)
        for b in model.net.biases:
            b.zero_()
    model._refresh_cache()
    x0, x1 = np.zeros((2, 3, 200, 6), np.float32)
    x0[..., 0], x1[..., 0] = 1.0, -1.0  # segment 0 is worth about +200, segment 1 about -130
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # float32 exp(330) would overflow
        p = model.pair_probabilities(x0, x1)
    assert p.shape == (2, 3) and p.dtype == np.float32
    np.testing.assert_array_equal(p, 0.0)
    np.testing.assert_array_equal(model.pair_probabilities(x1, x0), 1.0)
    np.testing.assert_allclose(model.pair_probabilities(x0, x0), 0.5)


def test_pair_rewards_are_the_learned_rewards_of_the_raw_steps():
    import gymnasium as gym

    from pbrl_gym import PreferenceEnv, ScriptedTeacher

    env = PreferenceEnv(gym.make("CartPole-v1"), segment_length=5, reward_updates=5,
                        teacher=ScriptedTeacher(), seed=0)  # fmt: skip
    env.reset(seed=0)
    for _ in range(60):
        _, _, term, trunc, _ = env.step(env.action_space.sample())
        if term or trunc:
            env.reset()
    env.request_feedback(5)
    batch = env.query(4)
    r0, r1 = env.reward_model.pair_rewards(batch)
    assert r0.shape == r1.shape == (4, 5)
    for i in range(4):  # one-hot action features back to the env's actions
        live = ~batch.absorbing0[i]
        raw = env.reward_model.relabel(batch.obs0[i][live], batch.act0[i][live].argmax(1))
        np.testing.assert_allclose(r0[i][live], raw, rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(r0[i][~live], 0.0, atol=1e-6)  # the absorbing state


def test_predict_and_relabel_refuse_mismatched_batches():
    from pbrl_gym import SpaceError

    model = RewardModel(ENC, PreferenceConfig(ensemble_size=2), seed=0)
    with pytest.raises(SpaceError, match="expected as many actions as observations; got 4 "
                                         "observations and 6 actions"):  # fmt: skip
        model.relabel(np.zeros((4, 3)), np.zeros((6, 2)))
    with pytest.raises(SpaceError, match="got 4 observations and 1 actions"):
        model.predict(np.zeros((4, 3)), np.zeros((1, 2)))
    with pytest.raises(SpaceError, match="expected chunk_size >= 1; got 0"):
        model.relabel(np.zeros((4, 3)), np.zeros((4, 2)), chunk_size=0)


def test_a_state_trained_with_other_action_inputs_is_refused():
    from pbrl_gym import StoreError

    with_actions = RewardModel(ENC, PreferenceConfig(ensemble_size=2), seed=0)
    state_only = RewardModel(ENC, PreferenceConfig(ensemble_size=2, action_inputs=False), seed=1)
    before = state_only.predict(np.zeros((2, 3)), np.ones((2, 2)))
    with pytest.raises(StoreError, match="trained with action_inputs=True; this one has "
                                         "action_inputs=False"):  # fmt: skip
        state_only.load_state_dict(with_actions.state_dict())
    np.testing.assert_array_equal(state_only.predict(np.zeros((2, 3)), np.ones((2, 2))), before)


def test_training_on_no_pairs_or_unlabelled_ones_raises_pbrl_errors():
    _, _, pair = one_pair()
    model = RewardModel(ENC, PreferenceConfig(reward_hidden_sizes=(8,)), seed=0)
    with pytest.raises(FeedbackError, match="needs at least one preference pair; got 0"):
        model.train(pair.select(np.zeros(1, bool)))
    with pytest.raises(FeedbackError, match=r"every pair needs a label; got 1 unlabelled \(NaN\)"):
        model.train(pair.labelled(np.array([np.nan]), "test", 0.0))
    for error in (FeedbackError, ConfigError, NonFiniteError):  # the built-ins they resemble too
        assert issubclass(error, PbRLError)
    assert issubclass(FeedbackError, ValueError) and issubclass(NonFiniteError, FloatingPointError)
