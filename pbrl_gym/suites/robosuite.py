"""robosuite manipulation tasks: ``robosuite/<Task>-<Robot>`` (e.g. ``robosuite/Lift-Panda``).

robosuite's own ``GymWrapper`` fails :func:`gymnasium.utils.env_checker.check_env` (its metadata
is ``None``, observations are ``float64`` and ``reset(seed=...)`` reseeds the global NumPy
generator). :class:`RobosuiteEnv` is a Gymnasium env of its own around ``robosuite.make``:

- Observations are one ``float32`` vector: the concatenation of ``keys`` (by default
  ``object-state`` then ``robot0_proprio-state``, as ``GymWrapper`` orders them); actions a
  ``float32`` Box in the controller's range (``[-1, 1]`` for the default controllers).
- robosuite draws object placements and joint noise from ``numpy.random``. The env runs every
  reset and step on a NumPy ``RandomState`` of its own, seeded from ``reset(seed=...)``, and
  puts the caller's global NumPy state back afterwards, so seeding is deterministic and the
  global generator is left alone.
- Rewards are dense (``reward_shaping=True``) Python floats; ``info["success"]`` is the
  task's ``_check_success()`` as a float, 0.0 or 1.0. Episodes are truncated after 500 steps
  (``max_episode_steps``) and never terminate early.
- Resets keep the compiled model (``hard_reset=False``): about 1 ms instead of 2 s.
- ``render_mode="rgb_array"`` gives ``width x height`` frames (128 x 128) from ``camera_name``
  (``"frontview"``), with shadows, reflections and anti-aliasing off unless
  ``fast_render=False``.
"""

from __future__ import annotations

import contextlib
import difflib
from collections.abc import Iterator, Sequence
from typing import Any

import gymnasium as gym
import numpy as np

from pbrl_gym.errors import ConfigError, UnknownEnvError
from pbrl_gym.suites._common import (
    DEFAULT_RENDER_SIZE,
    after_render,
    close_at_exit,
    configure_headless_gl,
    float32_box,
    simplify_rendering,
    suite_not_installed,
)

__all__ = ["MAX_EPISODE_STEPS", "PREFIX", "RobosuiteEnv", "make"]

PREFIX = "robosuite/"
"""Namespace of the ids this module handles."""

MAX_EPISODE_STEPS = 500
"""Default episode length (robomimic's horizon for Lift and PickPlaceCan)."""


def _import(env_id: str) -> Any:
    configure_headless_gl()
    try:
        import robosuite
    except ImportError as error:
        raise suite_not_installed("robosuite", "robosuite", env_id, error) from error
    return robosuite


@contextlib.contextmanager
def _global_numpy_state(state: dict[str, Any]) -> Iterator[None]:
    """Run the body with ``numpy.random`` in ``state["legacy"]``, then restore the caller's."""
    saved = np.random.get_state()
    np.random.set_state(state["legacy"])
    try:
        yield
    finally:
        state["legacy"] = np.random.get_state()
        np.random.set_state(saved)


class RobosuiteEnv(gym.Env):
    """A robosuite task as a checker-clean Gymnasium env with state observations.

    Args:
        task: robosuite environment name, e.g. ``"Lift"`` or ``"PickPlaceCan"``.
        robots: Robot name(s), e.g. ``"Panda"``.
        render_mode: ``None`` or ``"rgb_array"``.
        width: Frame width in pixels.
        height: Frame height in pixels.
        camera_name: Camera to render from.
        keys: Observation keys to concatenate; ``None`` for ``object-state`` and each robot's
            ``proprio-state``.
        reward_shaping: Dense (``True``) or sparse task reward.
        fast_render: Turn off shadows, reflections and anti-aliasing when rendering.
        **suite_kwargs: Further ``robosuite.make`` arguments (``control_freq``,
            ``controller_configs``, ``initialization_noise``, ``hard_reset``, ...).

    Example:
        >>> env = RobosuiteEnv("Lift", robots="Panda")
        >>> obs, info = env.reset(seed=0)
        >>> obs.dtype, env.action_space.shape, info["success"]
        (dtype('float32'), (7,), 0.0)
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 20}

    def __init__(
        self,
        task: str,
        robots: str | Sequence[str] = "Panda",
        render_mode: str | None = None,
        width: int = DEFAULT_RENDER_SIZE,
        height: int = DEFAULT_RENDER_SIZE,
        camera_name: str = "frontview",
        keys: Sequence[str] | None = None,
        reward_shaping: bool = True,
        fast_render: bool = True,
        **suite_kwargs: Any,
    ) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ConfigError(
                f"RobosuiteEnv({task!r}, render_mode={render_mode!r}): expected one of "
                f"{self.metadata['render_modes']} or None."
            )
        suite = _import(f"{PREFIX}{task}")
        for reserved in ("has_renderer", "has_offscreen_renderer", "use_camera_obs", "ignore_done"):
            if reserved in suite_kwargs:
                raise ConfigError(
                    f"RobosuiteEnv({task!r}, {reserved}=...): this argument is set by the adapter "
                    "(state observations, rendering through render_mode); remove it."
                )
        suite_kwargs.setdefault("hard_reset", False)
        suite_kwargs.setdefault("control_freq", 20)
        self.render_mode = render_mode
        self._width, self._height, self._camera_name = int(width), int(height), camera_name
        self._fast_render = fast_render
        self._renderer: Any = None
        self._renderer_model: Any = None
        # Unseeded, each instance draws its own placements (as Gymnasium's np_random does);
        # reset(seed=...) reseeds them.
        fresh = int(np.random.SeedSequence().generate_state(1)[0])
        self._rng_state = {"legacy": np.random.RandomState(fresh).get_state()}
        with _global_numpy_state(self._rng_state):
            self._env = suite.make(
                task,
                robots=robots,
                has_renderer=False,
                has_offscreen_renderer=False,
                use_camera_obs=False,
                ignore_done=True,
                horizon=10**9,  # episodes are truncated by TimeLimit (max_episode_steps)
                reward_shaping=reward_shaping,
                **suite_kwargs,
            )
            observation = self._env.reset()
        if keys is None:
            keys = ["object-state"] if "object-state" in observation else []
            keys += [f"robot{i}_proprio-state" for i in range(len(self._env.robots))]
        missing = [key for key in keys if key not in observation]
        cameras = [self._model.camera(i).name for i in range(self._model.ncam)]
        if missing or camera_name not in cameras:
            self.close()
            if missing:
                raise ConfigError(
                    f"RobosuiteEnv({task!r}, keys={list(keys)!r}): keys {missing} are not "
                    f"robosuite observations; available: {sorted(observation)}."
                )
            raise ConfigError(
                f"RobosuiteEnv({task!r}, camera_name={camera_name!r}): no such camera; "
                f"available: {cameras}."
            )
        self.keys: tuple[str, ...] = tuple(keys)
        """Observation keys, in the order they are concatenated."""
        size = sum(int(np.size(observation[key])) for key in self.keys)
        self.observation_space = float32_box(-np.inf, np.inf, (size,))
        low, high = self._env.action_spec
        self.action_space = float32_box(low, high)
        self.metadata = {**self.metadata, "render_fps": int(self._env.control_freq)}
        if render_mode is not None:
            close_at_exit(self)

    @property
    def robosuite_env(self) -> Any:
        """The wrapped ``robosuite`` environment."""
        return self._env

    def _observe(self, observation: dict[str, Any]) -> np.ndarray:
        return np.concatenate(
            [np.asarray(observation[key], dtype=np.float32).reshape(-1) for key in self.keys]
        )

    def _success(self) -> float:
        return float(bool(self._env._check_success()))

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset; ``seed`` reseeds the generator placements and joint noise are drawn from."""
        super().reset(seed=seed)
        if seed is not None:
            legacy = np.random.RandomState(int(self.np_random.integers(2**32)))
            self._rng_state["legacy"] = legacy.get_state()
        with _global_numpy_state(self._rng_state):
            observation = self._env.reset()
        if self._renderer is not None and self._renderer_model is not self._model:
            self._close_renderer()  # a hard reset recompiled the model
        return self._observe(observation), {"success": self._success()}

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Apply ``action`` for one control step (``1 / control_freq`` s)."""
        action = np.asarray(action, dtype=np.float64)
        with _global_numpy_state(self._rng_state):
            observation, reward, _, info = self._env.step(action)
        info = dict(info)
        info["success"] = self._success()
        return self._observe(observation), float(reward), False, False, info

    @property
    def _model(self) -> Any:
        return self._env.sim.model._model

    def render(self) -> np.ndarray | None:
        """An upright ``(height, width, 3)`` ``uint8`` frame when ``render_mode="rgb_array"``."""
        if self.render_mode != "rgb_array":
            return None
        import mujoco  # imported late: MUJOCO_GL must be set before mujoco is first imported

        if self._renderer is None:
            if self._fast_render:
                simplify_rendering(self._model)
            self._renderer = mujoco.Renderer(self._model, self._height, self._width)
            self._renderer_model = self._model
        self._renderer.update_scene(self._env.sim.data._data, camera=self._camera_name)
        frame = self._renderer.render().copy()
        after_render()
        return frame

    def _close_renderer(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def close(self) -> None:
        """Free the renderer and the simulation; closing twice is allowed."""
        self._close_renderer()
        env, self._env = getattr(self, "_env", None), None
        if env is not None:
            env.close()


def _parse(env_id: str) -> tuple[str, str]:
    name = env_id[len(PREFIX) :]
    task, _, robot = name.partition("-")
    return task, robot


def _register(env_id: str) -> None:
    suite = _import(env_id)
    if env_id in gym.registry:
        return
    task, robot = _parse(env_id)
    # two-arm tasks need a bimanual robot pair, which an id names no way to give
    tasks = sorted(t for t in suite.ALL_ENVIRONMENTS if not t.startswith("TwoArm"))
    robots = sorted(suite.ALL_ROBOTS)
    if task not in tasks or robot not in robots:
        wrong = (
            f"task {task!r} is not one of {', '.join(tasks)}"
            if task not in tasks
            else f"robot {robot!r} is not one of {', '.join(robots)}"
        )
        close = difflib.get_close_matches(task if task not in tasks else robot, tasks + robots)
        hint = f" Did you mean {close[0]!r}?" if close else ""
        raise UnknownEnvError(
            f"make({env_id!r}): expected 'robosuite/<Task>-<Robot>', e.g. 'robosuite/Lift-Panda', "
            f"but {wrong}.{hint}"
        )
    gym.register(
        id=env_id,
        entry_point=f"{__name__}:RobosuiteEnv",
        kwargs={"task": task, "robots": robot},
        max_episode_steps=MAX_EPISODE_STEPS,
    )


def make(env_id: str, **kwargs: Any) -> gym.Env:
    """Make a robosuite task as a checker-clean Gymnasium env.

    Args:
        env_id: ``"robosuite/<Task>-<Robot>"``, e.g. ``"robosuite/PickPlaceCan-Panda"``.
        **kwargs: :class:`RobosuiteEnv` arguments (``render_mode``, ``width``, ``height``,
            ``camera_name``, ``keys``, ``reward_shaping``, ``robosuite.make`` options) and
            :func:`gymnasium.make` options such as ``max_episode_steps``.

    Returns:
        The env; ``env.spec.id == env_id`` and ``env.spec.max_episode_steps == 500``.

    Raises:
        SuiteNotInstalledError: robosuite is not installed.
        UnknownEnvError: unknown task or robot (two-arm tasks are not adapted).
        ConfigError: a ``render_mode`` other than ``"rgb_array"``.

    Example:
        >>> env = make("robosuite/Lift-Panda")
        >>> env.observation_space.shape
        (53,)
    """
    _register(env_id)
    mode = kwargs.get("render_mode")
    if mode is not None and mode not in RobosuiteEnv.metadata["render_modes"]:
        # gym.make would wrap the env in HumanRendering instead of refusing
        raise ConfigError(
            f"make({env_id!r}, render_mode={mode!r}): expected one of "
            f"{RobosuiteEnv.metadata['render_modes']} or None."
        )
    return gym.make(env_id, **kwargs)
