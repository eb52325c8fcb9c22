"""Pieces shared by the suite adapters: headless GL, Dict flattening, success info, errors.

Every adapter in :mod:`pbrl_gym.suites` returns a plain Gymnasium env whose observations are a
flat ``float32`` :class:`~gymnasium.spaces.Box` that actually contains them, so it can be wrapped
in :class:`pbrl_gym.PreferenceEnv` and checked with :func:`gymnasium.utils.env_checker.check_env`
unchanged.
"""

from __future__ import annotations

import atexit
import os
import sys
import threading
import weakref
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from pbrl_gym.errors import SpaceError, SuiteNotInstalledError

__all__ = [
    "DEFAULT_RENDER_SIZE",
    "FlattenDictObservation",
    "Float32Observation",
    "SuccessInfo",
    "configure_headless_gl",
    "after_render",
    "close_at_exit",
    "float32_box",
    "simplify_rendering",
    "suite_not_installed",
]

DEFAULT_RENDER_SIZE: int = 128
"""Default width and height (pixels) of ``render_mode="rgb_array"`` frames: small enough to render
fast on a CPU, large enough for a person to judge a labelling clip."""


def configure_headless_gl() -> dict[str, str]:
    """Select MuJoCo's EGL backend when no display is available.

    MuJoCo reads ``MUJOCO_GL`` (and PyOpenGL reads ``PYOPENGL_PLATFORM``) when it is first
    imported, so this must run before ``mujoco``, ``dm_control`` or ``robosuite`` are imported.
    Values the user already set are never overwritten, and nothing is changed when a display
    (``DISPLAY`` or ``WAYLAND_DISPLAY``) is present, so ``render_mode="human"`` keeps working on
    desktops, nor on macOS and Windows (which have no EGL). With EGL,
    ``render_mode="rgb_array"`` works on a CPU-only machine (Mesa llvmpipe). pygame's video
    driver (``SDL_VIDEODRIVER``) is set to ``dummy`` in the same case, for classic control's
    frames.

    Returns:
        The values of ``MUJOCO_GL`` and ``PYOPENGL_PLATFORM`` after the call ("" when unset).

    Example:
        >>> from pbrl_gym.suites._common import configure_headless_gl
        >>> sorted(configure_headless_gl())
        ['MUJOCO_GL', 'PYOPENGL_PLATFORM']
    """
    headless = not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    if sys.platform.startswith("linux") and headless:  # macOS and Windows have no EGL
        os.environ.setdefault("MUJOCO_GL", "egl")
        os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])
        # pygame (classic control's rgb_array frames) then needs no display and prints no
        # "XDG_RUNTIME_DIR is invalid" error
        os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    return {key: os.environ.get(key, "") for key in ("MUJOCO_GL", "PYOPENGL_PLATFORM")}


def simplify_rendering(model: Any) -> None:
    """Turn off shadows, reflections and anti-aliasing of a MuJoCo model, in place.

    This only changes how frames look, and how fast they render on a CPU (Mesa llvmpipe):
    at 128 x 128, 2-5x faster without shadows and reflections, and about 2x faster again
    without multi-sample anti-aliasing. The dynamics are untouched. Call it before the first
    frame is rendered: the anti-aliasing setting is read when the GL context is created.

    Args:
        model: A ``mujoco.MjModel`` (e.g. ``env.unwrapped.model``).

    Example:
        >>> import mujoco
        >>> model = mujoco.MjModel.from_xml_string(
        ...     "<mujoco><worldbody><light castshadow='true'/></worldbody></mujoco>")
        >>> simplify_rendering(model); int(model.light_castshadow[0])
        0
    """
    model.light_castshadow[:] = 0
    model.mat_reflectance[:] = 0.0
    model.vis.quality.offsamples = 0


_RENDERING_ENVS: weakref.WeakSet[gym.Env] = weakref.WeakSet()
_EXIT_HOOK = {"atexit": False}


def _close_rendering_envs() -> None:
    for env in list(_RENDERING_ENVS):
        try:
            env.close()
        except Exception:  # best effort at interpreter exit
            pass


def close_at_exit(env: gym.Env) -> gym.Env:
    """Close ``env`` at interpreter exit if it is still alive, and return it.

    An env that renders holds an EGL context; if it is still open when the interpreter shuts
    down, MuJoCo's destructors run after EGL is gone and print ``EGLError`` tracebacks. Closing
    such envs when shutdown begins keeps the exit quiet. Only a weak reference is kept, so the
    env can be garbage-collected as usual.

    Example:
        >>> import gymnasium as gym
        >>> env = close_at_exit(gym.make("Pendulum-v1"))
    """
    _RENDERING_ENVS.add(env)
    return env


def after_render() -> None:
    """Call after a frame is rendered: keeps :func:`close_at_exit`'s hook ahead of EGL's where
    it is an :mod:`atexit` hook (see :func:`_register_exit_hook`).

    MuJoCo registers ``eglTerminate`` with :mod:`atexit` when it creates its first context;
    :mod:`atexit` runs hooks last-in first-out, so the hook is registered again after a frame.
    """
    if _EXIT_HOOK["atexit"]:
        atexit.unregister(_close_rendering_envs)
        atexit.register(_close_rendering_envs)


def _register_exit_hook() -> None:
    """Close the rendering envs when the interpreter starts to shut down.

    MuJoCo (at its first EGL context) and dm_control (when it is imported) register
    ``eglTerminate`` with :mod:`atexit` at moments no caller controls, and :mod:`atexit` runs
    hooks last-in first-out, so an :mod:`atexit` hook of ours can run after EGL is gone. The
    interpreter runs the hooks of ``threading._register_atexit`` (the one
    ``concurrent.futures`` uses) before any :mod:`atexit` hook, so the envs are closed there; an
    :mod:`atexit` hook kept last by :func:`after_render` is the fallback.
    """
    register = getattr(threading, "_register_atexit", None)
    if register is not None:
        try:
            register(_close_rendering_envs)
            return
        except RuntimeError:  # shutdown has begun
            pass
    _EXIT_HOOK["atexit"] = True
    atexit.register(_close_rendering_envs)


_register_exit_hook()


atexit.register(_close_rendering_envs)


def suite_not_installed(
    suite: str, extra: str, env_id: str, error: ImportError
) -> SuiteNotInstalledError:
    """Build the error raised when ``make`` is asked for a suite whose package is missing.

    Args:
        suite: Human-readable suite name, e.g. ``"Meta-World"``.
        extra: The pbrl-gym extra that installs it, e.g. ``"metaworld"``.
        env_id: The id that was requested.
        error: The original import error (its message names the missing module).

    Returns:
        A :class:`~pbrl_gym.errors.SuiteNotInstalledError` to raise ``from error``.
    """
    return SuiteNotInstalledError(
        f"make({env_id!r}) needs the {suite} suite, which could not be imported ({error}). "
        f"Install its extra in the pbrl-gym checkout: pip install -e '.[{extra}]'"
    )


def float32_box(low: Any, high: Any, shape: Sequence[int] | None = None) -> spaces.Box:
    """A ``float32`` Box whose bounds are the ``float32`` images of ``low`` and ``high``.

    Rounding both the bounds and the observations with the same monotone cast keeps every
    observation that was inside the ``float64`` bounds inside the ``float32`` ones.
    """
    low_arr = np.broadcast_to(np.asarray(low, dtype=np.float64), shape or np.shape(low))
    high_arr = np.broadcast_to(np.asarray(high, dtype=np.float64), shape or np.shape(high))
    return spaces.Box(low_arr.astype(np.float32), high_arr.astype(np.float32), dtype=np.float32)


class Float32Observation(gym.ObservationWrapper, gym.utils.RecordConstructorArgs):
    """Cast Box observations to ``float32`` and clip them into the (``float32``) space.

    Args:
        env: An env with a :class:`~gymnasium.spaces.Box` observation space.

    Example:
        >>> import gymnasium as gym
        >>> env = Float32Observation(gym.make("Pendulum-v1"))
        >>> env.reset(seed=0)[0].dtype
        dtype('float32')
    """

    def __init__(self, env: gym.Env) -> None:
        gym.utils.RecordConstructorArgs.__init__(self)
        gym.ObservationWrapper.__init__(self, env)
        space = env.observation_space
        if not isinstance(space, spaces.Box):
            raise SpaceError(
                f"Float32Observation expects a Box observation space, received {space!r}. "
                "Flatten Dict observations with FlattenDictObservation instead."
            )
        self.observation_space = float32_box(space.low, space.high)

    def observation(self, observation: np.ndarray) -> np.ndarray:
        """Return ``observation`` as ``float32``, clipped into the observation space."""
        space = self.observation_space
        return np.clip(np.asarray(observation, dtype=np.float32), space.low, space.high)


class FlattenDictObservation(gym.ObservationWrapper, gym.utils.RecordConstructorArgs):
    """Flatten a Dict observation of Box entries (or nested Dicts of them) into one ``float32``
    vector.

    Entries are concatenated in ``key_order``: the listed keys first (those present), then the
    remaining keys in the order of the Dict space (Gymnasium sorts plain dict keys
    alphabetically); nested Dicts are flattened in their own key order. The layout is given by
    :attr:`observation_keys` and :attr:`observation_slices`, so a flat observation can be split
    back into its parts.

    Args:
        env: An env with a :class:`~gymnasium.spaces.Dict` observation space of Box entries.
        key_order: Keys to put first, e.g. ``("observation", "achieved_goal", "desired_goal")``.

    Example:
        >>> import gymnasium as gym
        >>> from gymnasium import spaces
        >>> inner = gym.make("Pendulum-v1")
        >>> class DictObs(gym.ObservationWrapper):
        ...     def __init__(self, env):
        ...         super().__init__(env)
        ...         self.observation_space = spaces.Dict({"state": env.observation_space})
        ...     def observation(self, obs):
        ...         return {"state": obs}
        >>> env = FlattenDictObservation(DictObs(inner))
        >>> env.observation_space.shape, env.observation_slices["state"]
        ((3,), slice(0, 3, None))
    """

    def __init__(self, env: gym.Env, key_order: Sequence[str] = ()) -> None:
        gym.utils.RecordConstructorArgs.__init__(self, key_order=tuple(key_order))
        gym.ObservationWrapper.__init__(self, env)
        space = env.observation_space
        if not isinstance(space, spaces.Dict):
            raise SpaceError(
                f"FlattenDictObservation expects a Dict observation space, received {space!r}."
            )
        keys = [key for key in key_order if key in space.spaces]
        keys += [key for key in space.spaces if key not in keys]
        self._leaves: list[tuple[str, ...]] = []
        lows: list[np.ndarray] = []
        highs: list[np.ndarray] = []
        slices: dict[str, slice] = {}

        def walk(sub: spaces.Space, path: tuple[str, ...]) -> None:
            if isinstance(sub, spaces.Dict):
                for key, value in sub.spaces.items():
                    walk(value, (*path, key))
                return
            if not isinstance(sub, spaces.Box):
                raise SpaceError(
                    f"FlattenDictObservation expects Box (or Dict of Box) entries, but key "
                    f"{'/'.join(path)!r} holds {sub!r}."
                )
            start = sum(low.size for low in lows)
            lows.append(np.broadcast_to(sub.low, sub.shape).reshape(-1))
            highs.append(np.broadcast_to(sub.high, sub.shape).reshape(-1))
            self._leaves.append(path)
            if len(path) > 1:
                slices["/".join(path)] = slice(start, start + lows[-1].size)

        for key in keys:
            start = sum(low.size for low in lows)
            walk(space.spaces[key], (key,))
            slices[key] = slice(start, sum(low.size for low in lows))
        self.observation_keys: tuple[str, ...] = tuple(keys)
        """Top-level Dict keys in the order they appear in the flat observation."""
        self.observation_slices: dict[str, slice] = slices
        """Where each key's (flattened) entry lies in the flat observation; entries of nested
        Dicts also appear as ``"outer/inner"``."""
        self.observation_space = float32_box(np.concatenate(lows), np.concatenate(highs))

    def observation(self, observation: Mapping[str, Any]) -> np.ndarray:
        """Concatenate the entries of ``observation`` in :attr:`observation_keys` order."""
        parts = []
        for path in self._leaves:
            value: Any = observation
            for key in path:
                value = value[key]
            parts.append(np.asarray(value, dtype=np.float32).reshape(-1))
        flat = np.concatenate(parts)
        return np.clip(flat, self.observation_space.low, self.observation_space.high)


class SuccessInfo(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Report task success as ``info["success"]``, a float that is 0.0 or 1.0.

    Its maximum over an episode says whether the episode succeeded; the mean of that over
    evaluation episodes is the success rate. ``reward`` is also returned as a Python float.

    Args:
        env: The env to wrap.
        source: Where success comes from: an ``info`` key (e.g. ``"is_success"``) or a callable
            ``source(env, info) -> bool | float`` evaluated after every step.

    Example:
        >>> import gymnasium as gym
        >>> env = SuccessInfo(gym.make("Pendulum-v1"), source=lambda env, info: False)
        >>> _ = env.reset(seed=0)
        >>> env.step(env.action_space.sample())[4]["success"]
        0.0
    """

    def __init__(
        self,
        env: gym.Env,
        source: str | Callable[[gym.Env, dict[str, Any]], Any] = "success",
    ) -> None:
        gym.utils.RecordConstructorArgs.__init__(self, source=source, _disable_deepcopy=True)
        gym.Wrapper.__init__(self, env)
        self._source = source

    def _success(self, info: dict[str, Any]) -> float:
        if callable(self._source):
            value = self._source(self.env, info)
        else:
            value = info.get(self._source, False)
        return float(bool(value))

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        """Reset the env; ``info["success"]`` is 0.0 or 1.0 here too."""
        obs, info = self.env.reset(seed=seed, options=options)
        info = dict(info)
        info["success"] = self._success(info)
        return obs, info

    def render(self) -> Any:
        """Render the env (see :func:`after_render`)."""
        frame = self.env.render()
        after_render()
        return frame

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        """Step the env and add ``info["success"]``."""
        obs, reward, terminated, truncated, info = self.env.step(action)
        info = dict(info)
        info["success"] = self._success(info)
        return obs, float(reward), bool(terminated), bool(truncated), info
