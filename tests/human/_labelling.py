"""Shared helpers of the labelling tests (imported by name: ``from _labelling import ...``)."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import gymnasium as gym

from pbrl_gym import PreferenceEnv
from pbrl_gym.human import WebTeacher, WebTeacherConfig

CHROMIUM = "/usr/bin/chromium"
ARTIFACTS = Path(
    os.environ.get("PBRL_TEST_ARTIFACTS", Path(__file__).parents[2] / "test-artifacts")
)


def chromium_path() -> str | None:
    if os.path.exists(CHROMIUM):
        return CHROMIUM
    return shutil.which("chromium")


def queued_run(folder: Path, pairs: int = 4, segment_length: int = 20) -> WebTeacher:
    """A web teacher on HalfCheetah with ``pairs`` pairs of real rendered clips queued."""
    teacher = WebTeacher(folder, WebTeacherConfig(timeout_s=0))
    env = PreferenceEnv(
        gym.make("HalfCheetah-v5"), segment_length=segment_length, teacher=teacher,
        queries_per_feedback=pairs, reward_updates=2, seed=0,
    )  # fmt: skip
    env.reset(seed=0)
    for _ in range(4 * segment_length):
        env.step(env.action_space.sample())
    env.request_feedback()
    assert teacher.wait_rendered(120)
    teacher.env = env
    return teacher
