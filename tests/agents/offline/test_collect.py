from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from agents.offline import load_minari
from agents.offline.collect import collect_policy

gymnasium_robotics = pytest.importorskip("gymnasium_robotics")
gym.register_envs(gymnasium_robotics)


def test_collect_policy_writes_dict_observations_key_by_key(minari_root):
    """A Dict-observation env (PointMaze) round-trips through Minari into flat features."""
    env = gym.make("PointMaze_UMazeDense-v3", max_episode_steps=40)
    collect_policy(lambda obs: np.zeros(2, np.float32), env, "test/pointmaze/zero-v0",
                   episodes=2, noise=0.5, seed=3)  # fmt: skip
    ds = load_minari("test/pointmaze/zero-v0")
    assert ds.num_episodes == 2 and ds.num_transitions == 80
    # sorted Dict keys: achieved_goal (2), desired_goal (2), observation (4)
    assert ds.observations.shape == (80, 8)
    obs0, _ = env.reset(seed=3)
    expected = np.concatenate([obs0["achieved_goal"], obs0["desired_goal"], obs0["observation"]])
    np.testing.assert_allclose(ds.observations[0], expected, rtol=1e-6)
    # the position part of the observation is the achieved goal at every step
    np.testing.assert_allclose(ds.observations[:, 0:2], ds.observations[:, 4:6])
