"""Environments bundled with pbrl-gym, registered with Gymnasium on import.

Registered ids (Appendix D.1 of the STAR paper), each truncated after 120 steps:

* ``pbrl/Sokoban-Push-5x5-1-v0``, ``pbrl/Sokoban-Push-5x5-2-v0``
* ``pbrl/Sokoban-Push-6x6-1-v0``, ``pbrl/Sokoban-Push-6x6-2-v0``
* ``pbrl/Sokoban-Push-7x7-1-v0``, ``pbrl/Sokoban-Push-7x7-2-v0``

Example:
    >>> import gymnasium as gym
    >>> import pbrl_gym.envs
    >>> env = gym.make("pbrl/Sokoban-Push-5x5-1-v0")
    >>> env.spec.max_episode_steps
    120
"""

from __future__ import annotations

import gymnasium as gym

from pbrl_gym.envs.sokoban import SokobanEnv

__all__ = ["SokobanEnv", "SOKOBAN_IDS", "register_envs"]

#: Every Sokoban id registered by :func:`register_envs`.
SOKOBAN_IDS: tuple[str, ...] = tuple(
    f"pbrl/Sokoban-Push-{n}x{n}-{boxes}-v0" for n in (5, 6, 7) for boxes in (1, 2)
)


def register_envs() -> None:
    """Register the bundled environments with Gymnasium; a second call does nothing."""
    for env_id in SOKOBAN_IDS:
        if env_id in gym.registry:
            continue
        size = int(env_id.split("-")[2].split("x")[0])
        boxes = int(env_id.split("-")[3])
        gym.register(
            id=env_id,
            entry_point="pbrl_gym.envs.sokoban.env:SokobanEnv",
            max_episode_steps=120,
            kwargs={"dim_room": (size, size), "num_boxes": boxes},
        )


register_envs()
