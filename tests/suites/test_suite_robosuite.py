from __future__ import annotations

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
from pbrl_gym.suites.robosuite import RobosuiteEnv

pytest.importorskip("robosuite")

TASKS = ["robosuite/Lift-Panda", "robosuite/PickPlaceCan-Panda"]


@pytest.fixture(scope="module", params=TASKS)
def env(request):
    env = make(request.param)
    yield env
    env.close()


def test_spaces_metadata_and_success(env):
    assert env.observation_space.dtype == np.float32
    assert env.action_space.dtype == np.float32
    assert env.metadata["render_modes"] == ["rgb_array"]
    assert env.metadata["render_fps"] == 20
    assert env.spec.max_episode_steps == 500
    assert env.unwrapped.keys == ("object-state", "robot0_proprio-state")
    infos = assert_rollout_in_space(env, steps=20)
    assert all(info["success"] in (0.0, 1.0) for info in infos)
    assert all(isinstance(info["success"], float) for info in infos)


def test_gymnasium_check_env(env):
    check_gymnasium(env)


def test_sb3_check_env(env):
    check_sb3(env)


def test_reset_seed_is_deterministic_and_global_rng_is_untouched(env):
    state = np.random.get_state()[1].copy()
    assert_reset_deterministic(env)
    np.testing.assert_array_equal(np.random.get_state()[1], state)


def test_cube_placement_follows_the_seed():
    env = make("robosuite/Lift-Panda", keys=["cube_pos"])
    assert env.observation_space.shape == (3,)
    first = {tuple(env.reset(seed=seed)[0]) for seed in (1, 2, 3)}
    assert len(first) == 3
    assert tuple(env.reset(seed=2)[0]) in first
    env.close()
    # unseeded instances (the sub-envs of a vector env, say) do not replay one another
    a, b = (make("robosuite/Lift-Panda", keys=["cube_pos"]) for _ in range(2))
    assert not np.array_equal(a.reset()[0], b.reset()[0])
    a.close()
    b.close()


def test_rgb_array_rendering_headless():
    env = make("robosuite/Lift-Panda", render_mode="rgb_array")
    assert_frame(env)
    env.close()


def test_errors():
    with pytest.raises(UnknownEnvError, match=r"Did you mean 'Lift'"):
        make("robosuite/Lyft-Panda")
    with pytest.raises(UnknownEnvError, match=r"robot 'Pnda'"):
        make("robosuite/Lift-Pnda")
    with pytest.raises(ConfigError, match=r"render_mode='depth_array'"):
        RobosuiteEnv("Lift", render_mode="depth_array")
    with pytest.raises(ConfigError, match=r"keys \['cube'\]"):
        RobosuiteEnv("Lift", keys=["cube"])
    with pytest.raises(ConfigError, match=r"camera_name='top'.*'frontview'"):
        RobosuiteEnv("Lift", camera_name="top")


def test_preference_env_smoke():
    num_feedback, rewards = smoke_preference_env("robosuite/Lift-Panda", steps=300)
    assert num_feedback > 0
    assert np.all(np.isfinite(rewards))


def test_success_flag_follows_the_task(env):
    env.reset(seed=0)
    assert env.step(np.zeros(7, dtype=np.float32))[4]["success"] == 0.0
    if env.spec.id != "robosuite/Lift-Panda":
        return
    # Lift succeeds once the cube is above the table: lift it by hand.
    raw = env.unwrapped.robosuite_env
    joint = raw.cube.joints[0]
    qpos = raw.sim.data.get_joint_qpos(joint).copy()
    qpos[2] += 0.2
    raw.sim.data.set_joint_qpos(joint, qpos)
    raw.sim.forward()
    _, _, terminated, truncated, info = env.step(np.zeros(7, dtype=np.float32))
    assert info["success"] == 1.0 and not terminated and not truncated


def test_make_refuses_human_rendering_and_two_arm_tasks():
    with pytest.raises(
        ConfigError, match=r"render_mode='human'\): expected one of \['rgb_array'\]"
    ):
        make("robosuite/Lift-Panda", render_mode="human")
    with pytest.raises(UnknownEnvError, match=r"task 'TwoArmLift' is not one of"):
        make("robosuite/TwoArmLift-Panda")
