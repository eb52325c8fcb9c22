"""Plain Gymnasium ids, passed through unchanged.

Any id in Gymnasium's registry (``"HalfCheetah-v5"``, ``"CartPole-v1"``, or a namespaced id of
a package the user imported) is made with :func:`gymnasium.make` and returned as is: no
observation or reward is altered. ids registered by gymnasium-robotics are the exception; they
are adapted by :mod:`pbrl_gym.suites.robotics`.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym

from pbrl_gym.suites._common import close_at_exit

__all__ = ["is_registered", "make"]


def is_registered(env_id: str) -> bool:
    """Whether ``env_id`` is an exact id of Gymnasium's registry.

    Example:
        >>> is_registered("CartPole-v1"), is_registered("CartPole-v999")
        (True, False)
    """
    return env_id in gym.registry


def make(env_id: str, **kwargs: Any) -> gym.Env:
    """Make a registered Gymnasium env, unchanged (``gymnasium.make(env_id, **kwargs)``).

    Args:
        env_id: A Gymnasium id, e.g. ``"HalfCheetah-v5"``.
        **kwargs: Forwarded to :func:`gymnasium.make` (``render_mode``, ``width``, ...).

    Returns:
        The env :func:`gymnasium.make` returns (one that renders is closed at interpreter exit
        if still open, :func:`~pbrl_gym.suites._common.close_at_exit`).

    Example:
        >>> env = make("CartPole-v1")
        >>> env.observation_space.shape
        (4,)
    """
    env = gym.make(env_id, **kwargs)
    return env if kwargs.get("render_mode") is None else close_at_exit(env)
