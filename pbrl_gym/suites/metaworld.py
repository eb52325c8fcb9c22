"""Meta-World v3 single tasks: ``metaworld/<task>-v3`` (e.g. ``metaworld/button-press-v3``).

Meta-World's own ``Meta-World/MT1`` env picks a random task from a list on every reset and
declares a goal that is always zero although observations carry it, so it fails
:func:`gymnasium.utils.env_checker.check_env`. This adapter builds the task's env class directly:

- Observations (39 ``float32``: hand xyz, gripper, two object poses, the previous frame of the
  same 18 values, goal xyz) lie inside the observation space; the goal is visible and bounded
  by the task's goal space.
- The task (object and goal positions, Meta-World's ``rand_vec``) is drawn from the env's own
  generator at every reset, so ``reset(seed=s)`` always gives the same task and the same
  first observation. Pass ``task_seed`` to keep a single task for every episode instead.
- ``info["success"]`` is Meta-World's success flag as a float, 0.0 or 1.0. Episodes never
  terminate on success; they are truncated after 500 steps.
- ``render_mode="rgb_array"`` gives ``width x height`` frames (128 x 128) from ``camera_name``
  (``"corner2"``), upright (Meta-World's ``corner`` cameras are rolled by 180 degrees), with
  shadows, reflections and anti-aliasing off unless ``fast_render=False``.
"""

from __future__ import annotations

import difflib
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.utils import seeding

from pbrl_gym.errors import ConfigError, UnknownEnvError
from pbrl_gym.suites._common import (
    DEFAULT_RENDER_SIZE,
    Float32Observation,
    SuccessInfo,
    close_at_exit,
    configure_headless_gl,
    simplify_rendering,
    suite_not_installed,
)

__all__ = ["MAX_EPISODE_STEPS", "PREFIX", "MetaWorldAdapter", "make", "task_names"]

PREFIX = "metaworld/"
"""Namespace of the ids this module handles."""

MAX_EPISODE_STEPS = 500
"""Episode length: Meta-World's ``max_path_length``."""

_UPSIDE_DOWN_CAMERAS = frozenset({"corner", "corner2", "corner3", "corner4"})


def _import(env_id: str) -> Any:
    configure_headless_gl()
    try:
        from metaworld.env_dict import ALL_V3_ENVIRONMENTS
    except ImportError as error:
        raise suite_not_installed("Meta-World", "metaworld", env_id, error) from error
    return ALL_V3_ENVIRONMENTS


def task_names() -> list[str]:
    """The Meta-World v3 task names, e.g. ``"button-press-v3"``.

    Example:
        >>> "window-open-v3" in task_names()
        True
    """
    return sorted(_import(PREFIX))


class MetaWorldAdapter(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Seed a raw Meta-World env through ``reset(seed=...)`` and render frames upright.

    Args:
        env: An instance of a Meta-World v3 env class (e.g. ``SawyerButtonPressEnvV3``).
        task_seed: If given, one task drawn from this seed is used for every episode;
            otherwise a task is drawn from the env's generator at every reset.
        fast_render: Turn off shadows, reflections and anti-aliasing when rendering.

    Example:
        >>> from pbrl_gym.suites import make
        >>> env = make("metaworld/button-press-v3")
        >>> obs, info = env.reset(seed=0)
        >>> obs.shape, obs.dtype, info["success"]
        ((39,), dtype('float32'), 0.0)
    """

    def __init__(self, env: gym.Env, task_seed: int | None = None, fast_render: bool = True):
        gym.utils.RecordConstructorArgs.__init__(self, task_seed=task_seed, fast_render=fast_render)
        gym.Wrapper.__init__(self, env)
        raw: Any = env.unwrapped
        # Fully observable: the goal is part of the observation, bounded by the goal space.
        raw._partially_observable = False
        raw.__dict__.pop("sawyer_observation_space", None)  # a cached_property
        raw.observation_space = raw.sawyer_observation_space
        self.observation_space = raw.observation_space
        # A task is the env's rand_vec (object and goal positions).
        raw._set_task_called = True
        raw.seeded_rand_vec = True  # draw it from raw.np_random, never from np.random
        raw._freeze_rand_vec = task_seed is not None
        if task_seed is not None:
            rng, _ = seeding.np_random(task_seed)
            space = raw._random_reset_space
            raw._last_rand_vec = rng.uniform(space.low, space.high, size=space.low.size)
        if fast_render:
            simplify_rendering(raw.model)
        camera_id = raw.mujoco_renderer.camera_id
        self._rotate_frames = (
            camera_id is not None
            and camera_id >= 0
            and (raw.model.camera(camera_id).name in _UPSIDE_DOWN_CAMERAS)
        )

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset; ``seed`` reseeds the generator the task and initial state are drawn from."""
        if seed is not None:
            self.env.unwrapped.np_random, _ = seeding.np_random(seed)
        return self.env.reset(seed=seed, options=options)

    def render(self) -> Any:
        """Render a frame (upright) in the env's ``render_mode``."""
        frame = self.env.render()
        if self._rotate_frames and isinstance(frame, np.ndarray):
            frame = np.ascontiguousarray(frame[::-1, ::-1])
        return frame


def _make_env(
    task_name: str,
    render_mode: str | None = None,
    width: int = DEFAULT_RENDER_SIZE,
    height: int = DEFAULT_RENDER_SIZE,
    camera_name: str | None = "corner2",
    task_seed: int | None = None,
    fast_render: bool = True,
    reward_function_version: str = "v2",
) -> gym.Env:
    """Gymnasium entry point of ``metaworld/<task_name>`` (see :func:`make`)."""
    env_cls = _import(PREFIX + task_name)[task_name]
    raw = env_cls(
        render_mode=render_mode,
        camera_name=camera_name,
        width=int(width),
        height=int(height),
        reward_function_version=reward_function_version,
    )
    env: gym.Env = MetaWorldAdapter(raw, task_seed=task_seed, fast_render=fast_render)
    env = SuccessInfo(Float32Observation(env), source="success")
    return env if render_mode is None else close_at_exit(env)


def _register(env_id: str) -> None:
    names = _import(env_id)
    for name in names:
        if PREFIX + name not in gym.registry:
            gym.register(
                id=PREFIX + name,
                entry_point=f"{__name__}:_make_env",
                kwargs={"task_name": name},
                max_episode_steps=MAX_EPISODE_STEPS,
            )


def make(env_id: str, **kwargs: Any) -> gym.Env:
    """Make a Meta-World v3 task as a checker-clean Gymnasium env.

    Args:
        env_id: ``"metaworld/<task>-v3"``, e.g. ``"metaworld/window-open-v3"``.
        **kwargs: ``render_mode``, ``width``, ``height`` (pixels, 128), ``camera_name``
            (``"corner2"``), ``task_seed`` (``None``: a new task per reset),
            ``fast_render`` (``True``), ``reward_function_version`` (``"v2"``), and
            :func:`gymnasium.make` options such as ``max_episode_steps``.

    Returns:
        The adapted env; ``env.spec.id == env_id``.

    Raises:
        SuiteNotInstalledError: Meta-World is not installed.
        UnknownEnvError: ``env_id`` names no Meta-World v3 task.
        ConfigError: ``max_episode_steps`` exceeds Meta-World's limit of 500.

    Example:
        >>> env = make("metaworld/sweep-into-v3", task_seed=0)
        >>> env.spec.max_episode_steps
        500
    """
    _register(env_id)
    if env_id not in gym.registry:
        known = [PREFIX + name for name in task_names()]
        close = difflib.get_close_matches(env_id, known, n=3)
        hint = f" Did you mean {', '.join(map(repr, close))}?" if close else ""
        raise UnknownEnvError(
            f"make({env_id!r}): no such Meta-World task. Expected 'metaworld/<task>-v3' "
            f"with one of the {len(known)} v3 tasks, e.g. 'metaworld/button-press-v3'.{hint}"
        )
    steps = kwargs.get("max_episode_steps")
    if steps is not None and steps > MAX_EPISODE_STEPS:
        raise ConfigError(
            f"make({env_id!r}, max_episode_steps={steps}): Meta-World episodes last at most "
            f"{MAX_EPISODE_STEPS} steps; pass max_episode_steps <= {MAX_EPISODE_STEPS}."
        )
    return gym.make(env_id, **kwargs)
