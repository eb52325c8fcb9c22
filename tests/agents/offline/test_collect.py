from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from agents.offline import load_minari
from agents.offline.collect import collect, collect_policy
from pbrl_gym.errors import ConfigError


def test_collect_policy_writes_dict_observations_key_by_key(minari_root):
    """A Dict-observation env (PointMaze) round-trips through Minari into flat features."""
    gym.register_envs(pytest.importorskip("gymnasium_robotics"))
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


def _zero(obs):
    return np.zeros(1, np.float32)


@pytest.mark.parametrize("bad", ["medium", "pbrl/x-vv", "a b-v0", ""])
def test_malformed_dataset_ids_are_refused_before_any_episode(minari_root, bad):
    with pytest.raises(ConfigError, match=r"is not of the form \(namespace/\)name-vN"):
        collect_policy(_zero, gym.make("Pendulum-v1"), bad, episodes=1)
    with pytest.raises(ConfigError, match="is not of the form"):  # before the checkpoint is read
        collect("no/such/checkpoint.pt", bad, episodes=1)


def test_a_used_dataset_id_is_refused_before_any_episode(minari_root):
    env = gym.make("Pendulum-v1", max_episode_steps=5)
    collect_policy(_zero, env, "test/pendulum/used-v0", episodes=1)
    steps = []
    with pytest.raises(ConfigError, match=r"'test/pendulum/used-v0' already exists .*Raise its"):
        collect_policy(lambda o: steps.append(o) or _zero(o), env, "test/pendulum/used-v0", 1)
    assert steps == []
    assert load_minari("test/pendulum/used-v0").num_transitions == 5
