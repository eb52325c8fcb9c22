"""gymnasium-robotics ids: mazes (``PointMaze_UMaze-v3``, ``AntMaze_UMaze-v5``), Fetch, Shadow hand,
Adroit and Franka Kitchen.

The env comes from :func:`gymnasium.make` (after ``gym.register_envs(gymnasium_robotics)``) and
is adapted as follows:

- Dict goal observations are flattened (unless ``flatten=False``) into one ``float32`` vector
  in the order ``observation | achieved_goal | desired_goal`` (other keys follow, sorted);
  :attr:`FlattenDictObservation.observation_slices` gives the layout.
- ``info["success"]`` is a float, 0.0 or 1.0: the suite's ``info["success"]`` (mazes) or
  ``info["is_success"]`` (Fetch, hand). Rewards are Python floats.
- ``render_mode="rgb_array"`` frames are ``width x height`` (128 x 128 by default) for the
  MuJoCo-based envs, with shadows, reflections and anti-aliasing off unless
  ``fast_render=False``.
"""

from __future__ import annotations

import difflib
import re
from typing import Any

import gymnasium as gym

from pbrl_gym.errors import UnknownEnvError
from pbrl_gym.suites._common import (
    DEFAULT_RENDER_SIZE,
    FlattenDictObservation,
    Float32Observation,
    SuccessInfo,
    close_at_exit,
    configure_headless_gl,
    simplify_rendering,
    suite_not_installed,
)

__all__ = ["FAMILIES", "KEY_ORDER", "GoalSuccessInfo", "is_robotics_id", "make"]

FAMILIES = (
    "AntMaze_",
    "PointMaze_",
    "Fetch",
    "HandManipulate",
    "HandReach",
    "AdroitHand",
    "FrankaKitchen",
)
"""Prefixes of the gymnasium-robotics ids this module adapts."""

KEY_ORDER = ("observation", "achieved_goal", "desired_goal")
"""Order in which Dict observation keys are concatenated."""

_FAMILY_RE = re.compile("^(" + "|".join(map(re.escape, FAMILIES)) + ")")


def _register(env_id: str) -> None:
    configure_headless_gl()
    try:
        import gymnasium_robotics
    except ImportError as error:
        raise suite_not_installed("gymnasium-robotics", "robotics", env_id, error) from error
    gym.register_envs(gymnasium_robotics)


def is_robotics_id(env_id: str) -> bool:
    """Whether ``env_id`` belongs to gymnasium-robotics (by its family prefix or its registration).

    Example:
        >>> is_robotics_id("PointMaze_UMaze-v3"), is_robotics_id("HalfCheetah-v5")
        (True, False)
    """
    if _FAMILY_RE.match(env_id):
        return True
    spec = gym.registry.get(env_id)
    return spec is not None and str(spec.entry_point).startswith("gymnasium_robotics")


def make(
    env_id: str,
    *,
    render_mode: str | None = None,
    width: int = DEFAULT_RENDER_SIZE,
    height: int = DEFAULT_RENDER_SIZE,
    fast_render: bool = True,
    flatten: bool = True,
    **kwargs: Any,
) -> gym.Env:
    """Make a gymnasium-robotics env with flat ``float32`` observations and ``info["success"]``.

    Args:
        env_id: A gymnasium-robotics id, e.g. ``"PointMaze_UMaze-v3"`` or ``"FetchReach-v4"``.
        render_mode: ``None``, ``"rgb_array"`` or ``"human"``.
        width: Frame width in pixels (MuJoCo-based envs).
        height: Frame height in pixels (MuJoCo-based envs).
        fast_render: Turn off shadows, reflections and anti-aliasing when rendering.
        flatten: Flatten Dict goal observations (default). ``flatten=False`` keeps the
            suite's Dict observations and ``compute_reward``, as goal-relabelling methods
            (e.g. Stable-Baselines3's HER) expect.
        **kwargs: Forwarded to :func:`gymnasium.make` (e.g. ``maze_map``, ``continuing_task``).

    Returns:
        The adapted env.

    Raises:
        SuiteNotInstalledError: gymnasium-robotics is not installed.
        UnknownEnvError: gymnasium-robotics registers no such id.

    Example:
        >>> env = make("PointMaze_UMaze-v3")
        >>> env.observation_space.shape, env.observation_slices["desired_goal"]
        ((8,), slice(6, 8, None))
    """
    _register(env_id)
    spec = gym.registry.get(env_id)
    if spec is None:
        known = sorted(
            key
            for key, value in gym.registry.items()
            if str(value.entry_point).startswith("gymnasium_robotics")
        )
        family = _FAMILY_RE.match(env_id)
        same = [key for key in known if family and key.startswith(family.group(1))]
        close = difflib.get_close_matches(env_id, known, n=3)
        hint = f"Did you mean {', '.join(map(repr, close))}? " if close else ""
        raise UnknownEnvError(
            f"make({env_id!r}): gymnasium-robotics registers no such id. {hint}"
            f"Known ids of this family: {', '.join(same[:12]) or 'none'}"
            f"{', ...' if len(same) > 12 else ''} ({len(known)} gymnasium-robotics ids in all)."
        )
    if render_mode is not None:
        kwargs.update(width=int(width), height=int(height))
    env = gym.make(env_id, render_mode=render_mode, **kwargs)
    raw: Any = env.unwrapped
    if fast_render and hasattr(raw, "model"):
        simplify_rendering(raw.model)
    if not isinstance(env.observation_space, gym.spaces.Dict):
        env = SuccessInfo(Float32Observation(env), source=_success)
    elif flatten:
        env = FlattenDictObservation(SuccessInfo(env, source=_success), key_order=KEY_ORDER)
    else:
        env = GoalSuccessInfo(env, source=_success)
    return env if render_mode is None else close_at_exit(env)


class GoalSuccessInfo(SuccessInfo):
    """:class:`SuccessInfo` that keeps the goal-env API: ``compute_reward`` is forwarded.

    Example:
        >>> env = make("FetchReach-v4", flatten=False)
        >>> obs, _ = env.reset(seed=0)
        >>> float(env.compute_reward(obs["achieved_goal"], obs["desired_goal"], {})) <= 0.0
        True
    """

    def compute_reward(self, achieved_goal: Any, desired_goal: Any, info: Any) -> Any:
        """The suite's ``compute_reward(achieved_goal, desired_goal, info)``."""
        return self.env.unwrapped.compute_reward(achieved_goal, desired_goal, info)


def _success(env: gym.Env, info: dict[str, Any]) -> Any:
    if "tasks_to_complete" in info:  # Franka Kitchen: every task of the episode is done
        return not info["tasks_to_complete"]
    return info.get("success", info.get("is_success", False))
