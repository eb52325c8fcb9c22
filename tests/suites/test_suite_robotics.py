from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from _suite_testing import (
    assert_frame,
    assert_reset_deterministic,
    assert_rollout_in_space,
    check_gymnasium,
    check_sb3,
    smoke_preference_env,
)

from pbrl_gym.errors import UnknownEnvError
from pbrl_gym.suites import make

pytest.importorskip("gymnasium_robotics")

TASKS = ["PointMaze_UMaze-v3", "AntMaze_UMaze-v5", "FetchReach-v4"]


@pytest.fixture(params=TASKS)
def env(request):
    env = make(request.param)
    yield env
    env.close()


def test_goal_observations_are_flattened_in_the_documented_order(env):
    assert env.observation_keys == ("observation", "achieved_goal", "desired_goal")
    raw = gym.make(env.spec.id)
    raw_obs, _ = raw.reset(seed=4)
    obs, _ = env.reset(seed=4)
    for key, where in env.observation_slices.items():
        np.testing.assert_allclose(obs[where], raw_obs[key].astype(np.float32))
    raw.close()


def test_success_is_a_float_flag(env):
    infos = assert_rollout_in_space(env, steps=20)
    assert all(isinstance(info["success"], float) for info in infos)
    assert all(info["success"] in (0.0, 1.0) for info in infos)


def test_success_is_reported_when_the_goal_is_reached():
    env = make("PointMaze_UMaze-v3", continuing_task=False)
    obs, _ = env.reset(seed=0)
    goal = obs[env.observation_slices["desired_goal"]]
    # Teleport the ball onto the goal: the next step must report success.
    env.unwrapped.point_env.set_state(goal.astype(np.float64), np.zeros(2))
    _, _, terminated, _, info = env.step(np.zeros(2, dtype=np.float32))
    assert info["success"] == 1.0 and terminated
    env.close()


def test_franka_kitchen_succeeds_when_its_tasks_are_done():
    import mujoco

    env = make("FrankaKitchen-v1", tasks_to_complete=["microwave"])
    env.reset(seed=0)
    assert env.step(np.zeros(env.action_space.shape))[4]["success"] == 0.0
    raw = env.unwrapped
    raw.data.qpos[22], raw.data.qvel[:] = raw.goal["microwave"][0], 0.0  # the door at its goal
    mujoco.mj_forward(raw.model, raw.data)
    _, _, terminated, _, info = env.step(np.zeros(env.action_space.shape))
    assert terminated and info["tasks_to_complete"] == [] and info["success"] == 1.0
    env.close()


def test_gymnasium_check_env(env):
    check_gymnasium(env)


@pytest.mark.parametrize("env_id", TASKS)
def test_sb3_check_env_on_goal_dict_observations(env_id):
    # SB3 treats any env with compute_reward as a goal env; flatten=False keeps that API.
    env = make(env_id, flatten=False)
    assert isinstance(env.observation_space, gym.spaces.Dict)
    check_sb3(env)
    env.close()


def test_reset_seed_is_deterministic(env):
    assert_reset_deterministic(env)


@pytest.mark.parametrize("env_id", ["PointMaze_UMaze-v3", "FetchReach-v4"])
def test_rgb_array_rendering_headless(env_id):
    env = make(env_id, render_mode="rgb_array")
    assert_frame(env)
    env.close()


def test_unknown_id_of_a_known_family():
    with pytest.raises(UnknownEnvError, match=r"PointMaze_UMaze-v3"):
        make("PointMaze_UMaze-v9")


@pytest.mark.parametrize(
    "env_id", ["PointMaze_UMaze-v3", pytest.param("AntMaze_UMaze-v5", marks=pytest.mark.slow)]
)
def test_preference_env_smoke(env_id):
    num_feedback, rewards = smoke_preference_env(env_id, steps=300)
    assert num_feedback > 0
    assert np.all(np.isfinite(rewards))


def test_two_envs_with_the_same_seed_agree():
    a, b = make("AntMaze_UMaze-v5"), make("AntMaze_UMaze-v5")
    np.testing.assert_array_equal(a.reset(seed=11)[0], b.reset(seed=11)[0])
    action = np.full(8, 0.5, dtype=np.float32)
    np.testing.assert_array_equal(a.step(action)[0], b.step(action)[0])
    a.close()
    b.close()


@pytest.mark.slow
@pytest.mark.parametrize(
    "env_id",
    [
        "FrankaKitchen-v1",  # nested Dict goals
        "HandReach-v3",
        "HandManipulateBlock-v1",
        "AdroitHandDoor-v1",  # Box observations
        "FetchPickAndPlace-v4",
        "PointMaze_Medium_Diverse_GR-v3",
    ],
)
def test_other_families_pass_the_checker_and_render(env_id):
    env = make(env_id)
    # Franka Kitchen's raw env reuses its observation dicts (the inner passive checker says so);
    # the flat observations returned here are fresh arrays, which check_env asserts.
    check_gymnasium(env, allowed=(".*share an object.*",))
    assert_rollout_in_space(env, steps=10)
    env.close()
    env = make(env_id, render_mode="rgb_array")
    assert_frame(env)
    env.close()
