from __future__ import annotations

import gymnasium as gym
import numpy as np

from pbrl_gym.evaluation import collect_rollouts


def test_collect_rollouts_uses_the_given_policy_and_keeps_episodes_apart():
    seen = []

    def policy(obs):
        seen.append(obs)
        return np.float32([np.clip(obs[2], -2, 2)])  # a deterministic function of the state

    data = collect_rollouts(gym.make("Pendulum-v1"), episodes=2, seed=3, policy=policy)
    assert data.episode.tolist() == [0] * 200 + [1] * 200
    np.testing.assert_array_equal(data.obs, np.asarray(seen))
    np.testing.assert_allclose(data.act[:, 0], np.clip(data.obs[:, 2], -2, 2))
    again = collect_rollouts(gym.make("Pendulum-v1"), episodes=2, seed=3, policy=policy)
    np.testing.assert_array_equal(again.true_rewards, data.true_rewards)
    linear = collect_rollouts(gym.make("Pendulum-v1"), episodes=2, seed=3)
    assert not np.allclose(linear.act[:, 0], np.clip(linear.obs[:, 2], -2, 2))
