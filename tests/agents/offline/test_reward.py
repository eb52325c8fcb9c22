from __future__ import annotations

import numpy as np

from agents.offline.data import load_minari
from agents.offline.labels import scripted_pairs
from agents.offline.reward import fit_reward, relabel
from pbrl_gym import PreferenceConfig
from pbrl_gym.teachers import ScriptedTeacher

CFG = PreferenceConfig(ensemble_size=2, reward_hidden_sizes=(32, 32), reward_updates=100)


def test_learned_reward_ranks_the_dataset_episodes(pendulum_id):
    ds = load_minari(pendulum_id)
    pairs = scripted_pairs(ds, 60, ScriptedTeacher(), segment_length=50, seed=0)
    model, info = fit_reward(ds, pairs, CFG, seed=0)
    assert info["accuracy"] > 0.9
    r = relabel(ds, model)
    assert r.shape == (ds.num_transitions,) and r.dtype == np.float32
    true, learned = ds.episode_returns(), ds.episode_returns(r)
    # the three swing-up episodes score above the three damped ones under both rewards
    assert set(np.argsort(true)[-3:].tolist()) == {0, 1, 2}  # the swing-up episodes come first
    assert set(np.argsort(learned)[-3:].tolist()) == {0, 1, 2}
    obs = ds.observations.reshape(-1, 3)
    np.testing.assert_allclose(r[:50], model.predict(obs[:50], ds.actions[:50]), atol=1e-5)


def test_margin_bounds_the_learned_return_gap(pendulum_id):
    ds = load_minari(pendulum_id)
    pairs = scripted_pairs(ds, 60, ScriptedTeacher(), segment_length=50, seed=0)
    gaps = {}
    for margin in (0.0, 0.2):
        cfg = PreferenceConfig(ensemble_size=2, reward_hidden_sizes=(32, 32), reward_updates=150,
                                margin=margin, early_stop_accuracy=None)  # fmt: skip
        model, _ = fit_reward(ds, pairs, cfg, seed=0)
        r = relabel(ds, model)
        steps = np.arange(50)
        r0 = r[pairs.starts0[:, None] + steps].sum(1)
        r1 = r[pairs.starts1[:, None] + steps].sum(1)
        gaps[margin] = float(np.abs(r1 - r0).mean())
    # PMR (Eq. (7)) bounds a labelled pair's gap by log(0.8 / 0.2) = 1.39 at its optimum (here a
    # mean of 1.01); plain Bradley-Terry lets it grow (6.90)
    assert gaps[0.2] < np.log(0.8 / 0.2) + 0.3 and gaps[0.0] > 3 * gaps[0.2]


def test_relabel_scores_uint8_observations_as_the_model_was_trained_on_them():
    import gymnasium as gym

    from agents.offline.data import from_arrays

    rng = np.random.default_rng(0)
    n = 600
    pixels = rng.integers(0, 256, (n, 4)).astype(np.uint8)
    ds = from_arrays(pixels, rng.uniform(-1, 1, (n, 1)), pixels[:, 0] / 255.0,
                     np.zeros(n, bool), np.arange(n) % 100 == 99, env="Pendulum-v1",
                     observation_space=gym.spaces.Box(0, 255, (4,), np.uint8))  # fmt: skip
    assert ds.observations.max() <= 1.0  # stored as features, already scaled by 1/255
    pairs = scripted_pairs(ds, 40, ScriptedTeacher(), segment_length=20, seed=0)
    model, _ = fit_reward(ds, pairs, CFG, seed=0)
    act = ds.encoder.encode_act(ds.actions)
    np.testing.assert_allclose(
        relabel(ds, model), model.predict_features(ds.observations, act), atol=1e-5
    )
