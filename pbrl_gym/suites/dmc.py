"""DeepMind Control Suite: ``dm_control/<domain>-<task>-v0``.

The env comes from Shimmy's dm_control compatibility layer and is adapted as follows:

- Dict observations are flattened into one ``float32`` vector. Keys are concatenated in
  alphabetical order (the order of Shimmy's Dict space), e.g. ``cheetah-run`` gives
  ``position (8) | velocity (9)``; :attr:`FlattenDictObservation.observation_keys` and
  ``observation_slices`` give the layout.
- Actions are a ``float32`` Box (cast to dm_control's ``float64``); rewards are Python
  floats; ``metadata["render_fps"]`` is the control frequency (``1 / control_timestep``).
- Episodes are truncated by a ``TimeLimit`` at the task's own step limit (1000 for the
  suite's tasks; a composer task's time limit over its control step), so
  ``env.spec.max_episode_steps`` is set.
- ``render_mode="rgb_array"`` renders ``width x height`` frames (128 x 128 by default) from
  ``camera_id`` (0, or 2 for ``quadruped`` as in dm_control's pixel benchmarks), with shadows,
  reflections and anti-aliasing off unless ``fast_render=False``.
- ``reset(seed=...)`` reseeds the task's ``RandomState``, so it is deterministic.
"""

from __future__ import annotations

import difflib
from typing import Any

import gymnasium as gym
import numpy as np

from pbrl_gym.errors import ConfigError, UnknownEnvError
from pbrl_gym.suites._common import (
    DEFAULT_RENDER_SIZE,
    FlattenDictObservation,
    after_render,
    close_at_exit,
    configure_headless_gl,
    float32_box,
    simplify_rendering,
    suite_not_installed,
)

__all__ = ["PREFIX", "DMControlAdapter", "make"]

PREFIX = "dm_control/"
"""Namespace of the ids this module handles."""


class DMControlAdapter(FlattenDictObservation):
    """Flatten a Shimmy dm_control env's observations and fix its metadata and rewards.

    Args:
        env: A Shimmy ``DmControlCompatibilityV0`` env (possibly wrapped).
        fast_render: Turn off shadows, reflections and anti-aliasing (faster frames on a CPU).

    Example:
        >>> from pbrl_gym.suites import make
        >>> env = make("dm_control/cheetah-run-v0")
        >>> env.observation_space.shape, env.observation_keys
        ((17,), ('position', 'velocity'))
    """

    def __init__(self, env: gym.Env, fast_render: bool = True) -> None:
        gym.utils.RecordConstructorArgs.__init__(self, fast_render=fast_render)
        super().__init__(env)
        self._fast_render = fast_render
        inner_actions = env.action_space
        self._action_dtype = inner_actions.dtype
        self.action_space = float32_box(inner_actions.low, inner_actions.high)
        self.metadata = {
            **env.metadata,
            "render_fps": int(round(1.0 / env.unwrapped.control_timestep())),
        }
        self._simplify()

    def _simplify(self) -> None:
        if self._fast_render:
            simplify_rendering(self.env.unwrapped.physics.model)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset; ``seed`` reseeds the dm_control task's random state."""
        obs, info = super().reset(seed=seed, options=options)
        self._simplify()  # composer tasks may rebuild the model on reset
        return obs, info

    def render(self) -> Any:
        """Render a frame in the env's ``render_mode``."""
        frame = self.env.render()
        after_render()
        return frame

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Step with a ``float32`` (or any float) action; the reward is a Python float."""
        action = np.asarray(action, dtype=self._action_dtype)
        obs, reward, terminated, truncated, info = super().step(action)
        return obs, float(reward), bool(terminated), bool(truncated), info


def _default_camera(env_id: str) -> int:
    domain = env_id[len(PREFIX) :].split("-")[0]
    return 2 if domain == "quadruped" else 0


def _step_limit(raw: Any) -> float | None:
    """Steps per episode of a dm_control env: a Control Suite task's ``_step_limit``, or a
    composer task's time limit over its control timestep; None (or inf) without a limit."""
    limit = getattr(raw, "_step_limit", None)
    if limit is None and hasattr(raw, "_time_limit") and hasattr(raw, "control_timestep"):
        limit = round(float(raw._time_limit) / float(raw.control_timestep()))
        if not np.isfinite(float(raw._time_limit)):
            return None
    return limit


def make(
    env_id: str,
    *,
    render_mode: str | None = None,
    width: int = DEFAULT_RENDER_SIZE,
    height: int = DEFAULT_RENDER_SIZE,
    camera_id: int | None = None,
    fast_render: bool = True,
    **kwargs: Any,
) -> gym.Env:
    """Make a DeepMind Control task as a flat-``float32`` Gymnasium env.

    Args:
        env_id: ``"dm_control/<domain>-<task>-v0"``, e.g. ``"dm_control/walker-walk-v0"``.
        render_mode: ``None``, ``"rgb_array"`` or another mode Shimmy supports.
        width: Frame width in pixels.
        height: Frame height in pixels.
        camera_id: Camera to render from (default 0; 2 for ``quadruped``).
        fast_render: Turn off shadows, reflections and anti-aliasing when rendering.
        **kwargs: Forwarded to :func:`gymnasium.make` (e.g. ``max_episode_steps``).

    Returns:
        The adapted env.

    Raises:
        SuiteNotInstalledError: dm-control or Shimmy is not installed.
        UnknownEnvError: ``env_id`` is not a dm_control id Shimmy registers.

    Example:
        >>> env = make("dm_control/cartpole-swingup-v0", render_mode="rgb_array")
        >>> _ = env.reset(seed=0)
        >>> env.render().shape
        (128, 128, 3)
    """
    configure_headless_gl()
    try:
        import dm_control.suite  # noqa: F401  (shimmy registers no task without it)
        import shimmy
    except ImportError as error:
        raise suite_not_installed("DeepMind Control", "dmc", env_id, error) from error
    gym.register_envs(shimmy)
    if env_id not in gym.registry:
        # Control Suite ids (lower-case domains) first, then locomotion/manipulation ones.
        known = sorted(
            (key for key in gym.registry if key.startswith(PREFIX)),
            key=lambda key: (not key[len(PREFIX)].islower(), key),
        )
        close = difflib.get_close_matches(env_id, known, n=3)
        hint = f"Did you mean {', '.join(map(repr, close))}? " if close else ""
        raise UnknownEnvError(
            f"make({env_id!r}): no such DeepMind Control task. Expected "
            f"'dm_control/<domain>-<task>-v0'. {hint}Known ids include: "
            f"{', '.join(known[:8])}, ... ({len(known)} in all)."
        )
    from shimmy.dm_control_compatibility import DmControlCompatibilityV0

    modes = DmControlCompatibilityV0.metadata["render_modes"]
    if render_mode is not None and render_mode not in modes:
        raise ConfigError(
            f"make({env_id!r}, render_mode={render_mode!r}): expected one of {modes} or None."
        )
    render_kwargs: dict[str, Any] = {"width": int(width), "height": int(height)}
    if render_mode != "multi_camera":  # Shimmy renders every camera there and takes no id
        camera = _default_camera(env_id) if camera_id is None else int(camera_id)
        render_kwargs["camera_id"] = camera
    env = gym.make(env_id, render_mode=render_mode, render_kwargs=render_kwargs, **kwargs)
    step_limit = _step_limit(env.unwrapped._env)
    if "max_episode_steps" not in kwargs and step_limit is not None and np.isfinite(step_limit):
        env = gym.wrappers.TimeLimit(env, int(step_limit))
    adapter = DMControlAdapter(env, fast_render=fast_render)
    return adapter if render_mode is None else close_at_exit(adapter)
