from __future__ import annotations

import numpy as np
import pytest
from _suite_testing import (
    assert_frame,
    assert_reset_deterministic,
    assert_rollout_in_space,
    check_gymnasium,
    single_torch_thread,
    smoke_preference_env,
)

from pbrl_gym.errors import ConfigError, UnknownEnvError
from pbrl_gym.suites import make

pytest.importorskip("metaworld")

TASKS = ["metaworld/button-press-v3", "metaworld/window-open-v3"]
GOAL = slice(36, 39)


@pytest.fixture(params=TASKS)
def env(request):
    env = make(request.param)
    yield env
    env.close()


def test_observations_lie_inside_the_space_and_show_the_goal(env):
    assert env.observation_space.shape == (39,)
    assert env.spec.id in TASKS and env.spec.max_episode_steps == 500
    infos = assert_rollout_in_space(env, steps=30)
    obs, _ = env.reset(seed=0)
    assert np.any(obs[GOAL] != 0.0)  # Meta-World's own MT1 env declares the goal as [0, 0]
    assert all(info["success"] in (0.0, 1.0) for info in infos)
    assert all(isinstance(info["success"], float) for info in infos)


def test_gymnasium_check_env(env):
    check_gymnasium(env)


def test_sb3_learns_from_it():
    # SB3's check_env mistakes Meta-World's compute_reward(action, obs) for the goal-env API,
    # so check that an SB3 algorithm runs on the env instead.
    from stable_baselines3 import SAC

    env = make(TASKS[0])
    model = SAC(
        "MlpPolicy",
        env,
        learning_starts=32,
        batch_size=32,
        seed=0,
        device="cpu",
        policy_kwargs={"net_arch": [32, 32]},
    )
    with single_torch_thread():
        model.learn(total_timesteps=64)
    assert model.num_timesteps == 64
    env.close()


def test_reset_seed_fixes_the_task(env):
    assert_reset_deterministic(env)
    goals = {tuple(env.reset(seed=seed)[0][GOAL]) for seed in range(4)}
    assert len(goals) > 1  # a new task per seed


def test_task_seed_keeps_one_task_for_every_episode():
    env = make("metaworld/button-press-v3", task_seed=5)
    goals = {tuple(env.reset(seed=seed)[0][GOAL]) for seed in range(4)}
    goals |= {tuple(env.reset()[0][GOAL]) for _ in range(2)}
    assert len(goals) == 1
    other = make("metaworld/button-press-v3", task_seed=6)
    assert tuple(other.reset(seed=0)[0][GOAL]) not in goals
    env.close()
    other.close()


def test_global_numpy_rng_is_untouched():
    env = make(TASKS[0])
    state = np.random.get_state()[1].copy()
    env.reset(seed=0)
    for _ in range(5):
        env.step(env.action_space.sample())
    np.testing.assert_array_equal(np.random.get_state()[1], state)
    env.close()


def test_rgb_array_rendering_headless():
    env = make("metaworld/sweep-into-v3", render_mode="rgb_array")
    assert_frame(env)
    env.close()


def test_errors():
    with pytest.raises(UnknownEnvError, match=r"button-press-v3"):
        make("metaworld/button-pres-v3")
    with pytest.raises(ConfigError, match=r"at most 500"):
        make("metaworld/button-press-v3", max_episode_steps=1000)


def test_preference_env_smoke():
    num_feedback, rewards = smoke_preference_env("metaworld/button-press-v3", steps=300)
    assert num_feedback > 0
    assert np.all(np.isfinite(rewards))


@pytest.mark.slow
def test_every_task_passes_the_checker():
    from pbrl_gym.suites.metaworld import task_names

    assert len(task_names()) == 50
    for name in task_names():
        env = make(f"metaworld/{name}")
        check_gymnasium(env)
        assert_rollout_in_space(env, steps=50)
        env.close()


def test_scripted_policy_reaches_success():
    from metaworld.policies import SawyerButtonPressV3Policy

    env = make("metaworld/button-press-v3")
    policy = SawyerButtonPressV3Policy()
    obs, _ = env.reset(seed=0)
    successes = []
    for _ in range(150):
        action = np.clip(policy.get_action(obs), -1.0, 1.0).astype(np.float32)
        obs, _, terminated, _, info = env.step(action)
        successes.append(info["success"])
    assert max(successes) == 1.0 and not terminated  # success does not end the episode
    env.close()


def test_two_envs_with_the_same_seed_agree():
    a, b = make(TASKS[1]), make(TASKS[1])
    np.testing.assert_array_equal(a.reset(seed=11)[0], b.reset(seed=11)[0])
    action = np.full(4, 0.5, dtype=np.float32)
    np.testing.assert_array_equal(a.step(action)[0], b.step(action)[0])
    a.close()
    b.close()
