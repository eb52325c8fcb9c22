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

from pbrl_gym.errors import ConfigError, UnknownEnvError
from pbrl_gym.suites import make

pytest.importorskip("shimmy")

TASKS = ["dm_control/cheetah-run-v0", "dm_control/walker-walk-v0"]


@pytest.fixture(params=TASKS)
def env(request):
    env = make(request.param)
    yield env
    env.close()


def test_spaces_are_flat_float32(env):
    assert isinstance(env.observation_space, gym.spaces.Box)
    assert env.observation_space.dtype == np.float32
    assert env.action_space.dtype == np.float32
    assert env.spec.max_episode_steps == 1000
    assert env.metadata["render_fps"] == round(1.0 / env.unwrapped.control_timestep())
    assert_rollout_in_space(env, steps=20)


def test_key_order_is_documented_and_matches_the_dict():
    env = make("dm_control/cheetah-run-v0")
    assert env.observation_keys == ("position", "velocity")
    assert env.observation_slices == {"position": slice(0, 8), "velocity": slice(8, 17)}
    obs, _ = env.reset(seed=3)
    raw = env.unwrapped._env.physics
    np.testing.assert_allclose(obs[env.observation_slices["position"]], raw.data.qpos[1:], 1e-6)
    np.testing.assert_allclose(obs[env.observation_slices["velocity"]], raw.data.qvel, 1e-6)
    env.close()


def test_gymnasium_check_env(env):
    check_gymnasium(env)


def test_sb3_check_env(env):
    check_sb3(env)


def test_reset_seed_is_deterministic(env):
    assert_reset_deterministic(env)


def test_two_envs_with_the_same_seed_agree():
    a, b = make(TASKS[0]), make(TASKS[0])
    np.testing.assert_array_equal(a.reset(seed=11)[0], b.reset(seed=11)[0])
    action = np.full(a.action_space.shape, 0.3, dtype=np.float32)
    np.testing.assert_array_equal(a.step(action)[0], b.step(action)[0])
    a.close()
    b.close()


def test_rgb_array_rendering_headless():
    env = make("dm_control/cheetah-run-v0", render_mode="rgb_array")
    assert_frame(env)
    env.close()
    env = make("dm_control/walker-walk-v0", render_mode="rgb_array", width=96, height=64)
    assert_frame(env, height=64, width=96)
    env.close()


def test_unknown_task_suggests_close_ids():
    with pytest.raises(UnknownEnvError, match=r"cheetah-run-v0"):
        make("dm_control/cheetah-runn-v0")


def test_render_modes_are_checked_and_multi_camera_renders():
    with pytest.raises(ConfigError, match=r"render_mode='rgbarray'\): expected one of \["):
        make("dm_control/cartpole-swingup-v0", render_mode="rgbarray")
    env = make("dm_control/cartpole-swingup-v0", render_mode="multi_camera", width=32, height=32)
    env.reset(seed=0)
    frames = env.render()
    assert frames.ndim == 3 and frames.shape[0] == 32  # every camera side by side
    env.close()


def test_a_composer_task_has_its_episode_length_as_the_time_limit():
    env = make("dm_control/reach_site_features-v0")
    assert env.spec.max_episode_steps == 250  # 10 s at a 0.04 s control step
    env.reset(seed=0)
    steps, truncated = 0, False
    while not truncated:
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        steps += 1
        assert not terminated
    assert steps == 250
    env.close()


def test_preference_env_smoke():
    num_feedback, rewards = smoke_preference_env("dm_control/cheetah-run-v0", steps=300)
    assert num_feedback > 0
    assert np.all(np.isfinite(rewards))


def _control_suite_ids() -> list[str]:
    import re

    import shimmy

    gym.register_envs(shimmy)
    pattern = r"dm_control/[a-z_]+-[a-z_0-9]+-v0"
    generic = "dm_control/compatibility-env-v0"  # wraps a user-given dm_env, not a task
    return sorted(k for k in gym.registry if re.fullmatch(pattern, k) and k != generic)


@pytest.mark.slow
def test_every_control_suite_task_passes_the_checker():
    ids = _control_suite_ids()
    assert len(ids) > 20
    for env_id in ids:
        env = make(env_id)
        # quadruped's and lqr's action bounds are the tasks' own: not [-1, 1].
        check_gymnasium(env, allowed=(".*symmetric and normalized space.*",))
        assert_rollout_in_space(env, steps=20)
        env.close()
