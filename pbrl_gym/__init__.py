"""pbrl-gym: make any Gymnasium environment preference-based.

Example:
    >>> import gymnasium as gym
    >>> import pbrl_gym
    >>> env = pbrl_gym.PreferenceEnv(gym.make("Pendulum-v1"), segment_length=10, seed=0)
    >>> obs, info = env.reset(seed=0)
    >>> obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    >>> isinstance(reward, float) and "true_reward" in info
    True
"""

from __future__ import annotations

from pbrl_gym import envs as envs  # registers the bundled environments with Gymnasium
from pbrl_gym._api import find_preference_env
from pbrl_gym.config import PreferenceConfig
from pbrl_gym.env import PreferenceEnv
from pbrl_gym.errors import (
    ConfigError,
    FeedbackError,
    FeedbackNotSavedError,
    PbRLError,
    QueryError,
    SpaceError,
    StoreError,
)
from pbrl_gym.pairs import PairBatch
from pbrl_gym.reward_model import RewardModel
from pbrl_gym.store import PreferenceStore
from pbrl_gym.suites import make
from pbrl_gym.teachers import ScriptedTeacher, Teacher
from pbrl_gym.vector import PreferenceVectorEnv

__version__ = "0.1.0"

__all__ = [
    "make",
    "find_preference_env",
    "PreferenceEnv",
    "PreferenceVectorEnv",
    "PairBatch",
    "PreferenceConfig",
    "RewardModel",
    "PreferenceStore",
    "ScriptedTeacher",
    "Teacher",
    "PbRLError",
    "SpaceError",
    "QueryError",
    "FeedbackError",
    "StoreError",
    "FeedbackNotSavedError",
    "ConfigError",
]
