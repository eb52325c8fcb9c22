"""Checks shared by the suite tests (imported by the ``test_suite_*.py`` modules)."""

from __future__ import annotations

import contextlib
import warnings
from collections.abc import Iterator

import gymnasium as gym
import numpy as np
from gymnasium.utils.env_checker import check_env

import pbrl_gym
from pbrl_gym.suites import make

__all__ = [
    "assert_frame",
    "assert_reset_deterministic",
    "assert_rollout_in_space",
    "check_gymnasium",
    "check_sb3",
    "single_torch_thread",
    "smoke_preference_env",
]


def _ignore_expected_warnings() -> None:
    # Unbounded state spaces and check_env's "use env.unwrapped" note are expected.
    warnings.filterwarnings("ignore", message=".*infinity.*")
    warnings.filterwarnings("ignore", message=".*different from the unwrapped.*")


def check_gymnasium(env: gym.Env, allowed: tuple[str, ...] = ()) -> None:
    """Gymnasium's ``check_env``, failing on its warnings too (e.g. an observation outside the
    space) except those matching ``allowed``; the render path is tested separately (there is no
    display for ``"human"``)."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for message in allowed:
            warnings.filterwarnings("ignore", message=message)
        _ignore_expected_warnings()
        warnings.filterwarnings("ignore", category=DeprecationWarning)
        # Meta-World tasks whose goal has a fixed coordinate (docs/suites.md).
        warnings.filterwarnings("ignore", message=".*maximum and minimum values are equal.*")
        check_env(env, skip_render_check=True)


def check_sb3(env: gym.Env) -> None:
    """Stable-Baselines3's ``check_env``, failing on any of its warnings."""
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        _ignore_expected_warnings()
        warnings.filterwarnings("ignore", category=DeprecationWarning)
        sb3_check_env(env, warn=True)


def rollout(env: gym.Env, seed: int, steps: int) -> list[np.ndarray]:
    """Observations of ``steps`` seeded random steps after ``reset(seed=seed)``."""
    obs, _ = env.reset(seed=seed)
    env.action_space.seed(seed)
    observations = [obs]
    for _ in range(steps):
        obs, _, terminated, truncated, _ = env.step(env.action_space.sample())
        observations.append(obs)
        if terminated or truncated:
            break
    return observations


def assert_reset_deterministic(env: gym.Env, steps: int = 5) -> None:
    """Same seed, same trajectory; another seed, another first observation."""
    first = rollout(env, seed=7, steps=steps)
    again = rollout(env, seed=7, steps=steps)
    other = rollout(env, seed=8, steps=0)
    assert len(first) == len(again)
    for a, b in zip(first, again, strict=True):
        np.testing.assert_array_equal(a, b)
    assert not np.array_equal(first[0], other[0])


def assert_rollout_in_space(env: gym.Env, steps: int, seed: int = 0) -> list[dict]:
    """Random steps: float32 observations inside the space, float rewards; returns the infos."""
    obs, info = env.reset(seed=seed)
    env.action_space.seed(seed)
    infos = [info]
    for _ in range(steps):
        assert obs.dtype == np.float32 and obs in env.observation_space
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        assert isinstance(reward, float) and np.isfinite(reward)
        infos.append(info)
        if terminated or truncated:
            obs, info = env.reset()
    return infos


def assert_frame(env: gym.Env, height: int = 128, width: int = 128) -> np.ndarray:
    """``render()`` gives a non-blank ``(height, width, 3)`` uint8 frame that changes with time."""
    env.reset(seed=0)
    frame = env.render()
    assert isinstance(frame, np.ndarray)
    assert frame.shape == (height, width, 3) and frame.dtype == np.uint8
    assert frame.max() > 0 and frame.std() > 1.0  # not blank, not one flat colour
    env.action_space.seed(0)
    for _ in range(5):
        env.step(env.action_space.sample())
    assert not np.array_equal(env.render(), frame)
    return frame


@contextlib.contextmanager
def single_torch_thread() -> Iterator[None]:
    """Run torch on one thread: for tiny nets it is ~3x faster on a busy 2-core machine."""
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(threads)


def smoke_preference_env(
    env_id: str, steps: int = 300, **make_kwargs: object
) -> tuple[int, list[float]]:
    """A few hundred steps of STAR on ``PreferenceEnv(make(env_id))`` with the scripted teacher.

    Returns:
        The number of labels collected and the learned rewards of 20 policy steps afterwards.
    """
    from agents.star import STAR

    with single_torch_thread():
        return _smoke_star(STAR, env_id, steps, **make_kwargs)


def _smoke_star(
    STAR: type, env_id: str, steps: int, **make_kwargs: object
) -> tuple[int, list[float]]:
    env = pbrl_gym.PreferenceEnv(
        make(env_id, **make_kwargs),
        segment_length=10,
        teacher=pbrl_gym.ScriptedTeacher(seed=0),
        queries_per_feedback=5,
        max_feedback=10,
        reward_updates=5,
        seed=0,
    )
    config = STAR.default_config().scaled(
        (32,), 32, seed_steps=50, pretrain_steps=50, feedback_every=100, buffer_size=steps
    )
    events: list[str] = []
    agent = STAR(env, config, seed=0).learn(steps, logger=lambda event, *_: events.append(event))
    assert "feedback" in events
    rewards: list[float] = []
    obs, _ = env.reset(seed=1)
    for _ in range(20):
        obs, reward, terminated, truncated, info = env.step(agent.predict(obs))
        assert np.isfinite(info["true_reward"])
        rewards.append(reward)
        if terminated or truncated:
            obs, _ = env.reset()
    num_feedback = env.num_feedback
    env.close()
    return num_feedback, rewards
