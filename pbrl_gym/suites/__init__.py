"""One call to get a clean Gymnasium env from any supported suite: :func:`make`.

=====================  =============================================  ====================
Suite                  id                                             extra
=====================  =============================================  ====================
Gymnasium              any registered id, e.g. ``HalfCheetah-v5``     (core)
DeepMind Control       ``dm_control/<domain>-<task>-v0``              ``dmc``
Meta-World v3          ``metaworld/<task>-v3``                        ``metaworld``
robosuite              ``robosuite/<Task>-<Robot>``                   ``robosuite``
gymnasium-robotics     ``PointMaze_UMaze-v3``, ``AntMaze_UMaze-v5``,  ``robotics``
                       ``FetchReach-v4``, ...
=====================  =============================================  ====================

Adapted envs have flat ``float32`` Box observations that lie inside their space, Python-float
rewards, deterministic ``reset(seed=...)``, ``info["success"]`` (a float, 0.0 or 1.0) where the
suite defines success, and ``render_mode="rgb_array"`` at 128 x 128 pixels. On Linux,
importing this package selects MuJoCo's headless EGL backend (``MUJOCO_GL=egl``,
``PYOPENGL_PLATFORM=egl``) unless these variables are already set or a display is available;
it must therefore be imported before ``mujoco``, ``dm_control`` or ``robosuite``. See
``docs/suites.md``.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym

from pbrl_gym.errors import UnknownEnvError
from pbrl_gym.suites import dmc, gymnasium_ids, metaworld, robosuite, robotics
from pbrl_gym.suites._common import configure_headless_gl

__all__ = ["KNOWN_PREFIXES", "check_env_id", "make"]

configure_headless_gl()

KNOWN_PREFIXES: tuple[str, ...] = (dmc.PREFIX, metaworld.PREFIX, robosuite.PREFIX) + tuple(
    robotics.FAMILIES
)
"""id prefixes :func:`make` adapts; any other id must be registered with Gymnasium."""


def make(env_id: str, **kwargs: Any) -> gym.Env:
    """Make a Gymnasium env from any supported suite, ready for :class:`pbrl_gym.PreferenceEnv`.

    Args:
        env_id: ``"dm_control/<domain>-<task>-v0"``, ``"metaworld/<task>-v3"``,
            ``"robosuite/<Task>-<Robot>"``, a gymnasium-robotics id (``"PointMaze_UMaze-v3"``)
            or any id registered with Gymnasium (passed through unchanged).
        **kwargs: Suite options, e.g. ``render_mode="rgb_array"``, ``width``, ``height``;
            see :func:`pbrl_gym.suites.dmc.make`, :func:`pbrl_gym.suites.metaworld.make`,
            :func:`pbrl_gym.suites.robosuite.make` and :func:`pbrl_gym.suites.robotics.make`.

    Returns:
        A Gymnasium env.

    Raises:
        UnknownEnvError: No suite knows ``env_id``; the message lists the known prefixes.
        SuiteNotInstalledError: The suite's package is missing; the message names the extra.

    Example:
        >>> from pbrl_gym.suites import make
        >>> env = make("dm_control/cheetah-run-v0", render_mode="rgb_array")
        >>> obs, info = env.reset(seed=0)
        >>> obs.shape, env.render().shape
        ((17,), (128, 128, 3))
    """
    check_env_id(env_id)
    if env_id.startswith(dmc.PREFIX):
        return dmc.make(env_id, **kwargs)
    if env_id.startswith(metaworld.PREFIX):
        return metaworld.make(env_id, **kwargs)
    if env_id.startswith(robosuite.PREFIX):
        return robosuite.make(env_id, **kwargs)
    if robotics.is_robotics_id(env_id):
        return robotics.make(env_id, **kwargs)
    return gymnasium_ids.make(env_id, **kwargs)


def check_env_id(env_id: Any) -> None:
    """Raise :class:`UnknownEnvError` unless :func:`make` knows ``env_id`` (by its suite's prefix
    or Gymnasium's registry); nothing is imported or built.

    Example:
        >>> check_env_id("dm_control/cheetah-run-v0")
        >>> check_env_id("HalfCheetah-v9")
        Traceback (most recent call last):
        ...
        pbrl_gym.errors.UnknownEnvError: make('HalfCheetah-v9'): unknown env id. ...
    """
    if not isinstance(env_id, str):
        raise UnknownEnvError(
            f"make({env_id!r}): expected an env id string such as 'metaworld/button-press-v3', "
            f"received {type(env_id).__name__}."
        )
    known = env_id.startswith((dmc.PREFIX, metaworld.PREFIX, robosuite.PREFIX))
    if known or robotics.is_robotics_id(env_id) or gymnasium_ids.is_registered(env_id):
        return
    raise UnknownEnvError(
        f"make({env_id!r}): unknown env id. Expected an id starting with one of "
        f"{', '.join(repr(prefix) for prefix in KNOWN_PREFIXES)}, or an id registered with "
        "Gymnasium (e.g. 'HalfCheetah-v5'; import the package that registers it first)."
    )
