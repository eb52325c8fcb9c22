"""A Gymnasium-native Sokoban following Appendix D.1 of the STAR paper.

Observation: the map as an ``(H, W, 3)`` float32 image with **one pixel per cell**, the RGB
colour of the cell's content divided by 255 (gym-sokoban's ``tiny_rgb_array`` palette, see
:data:`pbrl_gym.envs.sokoban.render.OBS_COLORS`). Every cell content has its own colour, so the
observation determines the state and can be hashed. With ``observation="one_hot"`` the map is
instead ``(H, W, 7)`` with **one channel per cell content** (:data:`CELL_NAMES` order), 1 where
the cell holds it and 0 elsewhere: the same information, without a network having to tell
colours apart.

Actions (``Discrete(8)``): ``0-3`` move left, right, up, down without pushing (blocked by a box),
``4-7`` push left, right, up, down (push the box in that direction if the cell behind it is free,
otherwise just move). Walking into a wall or an immovable box leaves the state unchanged.

Reward: ``-0.1`` per step, ``+1`` when a box is pushed onto a target, ``-1`` when pushed off one,
``+10`` more when all boxes are on targets, which terminates the episode. The registered ids
truncate after 120 steps (a Gymnasium ``TimeLimit``).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from pbrl_gym.envs.sokoban.generator import DIRECTIONS, Room, generate_room
from pbrl_gym.envs.sokoban.render import (
    CELL_NAMES,
    observation_image,
    one_hot_observation,
    render_frame,
)
from pbrl_gym.errors import ConfigError, SpaceError

__all__ = ["SokobanEnv", "ACTION_NAMES"]

#: Names of the eight actions, in action-index order.
ACTION_NAMES: tuple[str, ...] = (
    "left",
    "right",
    "up",
    "down",
    "push-left",
    "push-right",
    "push-up",
    "push-down",
)

_WALL, _FLOOR, _TARGET, _BOX_ON_TARGET, _BOX, _PLAYER, _PLAYER_ON_TARGET = range(7)

_OBSERVATIONS = {"rgb": observation_image, "one_hot": one_hot_observation}


class SokobanEnv(gym.Env[np.ndarray, np.int64]):
    """Sokoban with a new random solvable room at every reset.

    Args:
        dim_room: ``(height, width)`` of the room, wall border included.
        num_boxes: Number of boxes (and targets).
        render_mode: ``None`` or ``"rgb_array"`` (a 16-pixel tile per cell).
        step_penalty: Reward added at every step.
        box_reward: Reward for pushing a box onto a target (its negative for pushing one off).
        finish_reward: Extra reward when every box is on a target.
        observation: ``"rgb"`` (one RGB pixel per cell, the default) or ``"one_hot"`` (one
            channel per cell content).

    ``reset(options={"room": room})`` starts from a given :class:`Room` instead of a random one:
    of size ``dim_room`` with a wall border, ``num_boxes`` boxes and as many targets, and the
    player and the boxes on distinct floor cells.

    Example:
        >>> env = SokobanEnv(dim_room=(5, 5), num_boxes=1)
        >>> obs, info = env.reset(seed=0)
        >>> obs.shape, obs.dtype.name
        ((5, 5, 3), 'float32')
        >>> obs, reward, terminated, truncated, info = env.step(4)
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 4}

    def __init__(
        self,
        dim_room: tuple[int, int] = (5, 5),
        num_boxes: int = 1,
        render_mode: str | None = None,
        step_penalty: float = -0.1,
        box_reward: float = 1.0,
        finish_reward: float = 10.0,
        observation: str = "rgb",
    ) -> None:
        if (
            not isinstance(dim_room, tuple | list)
            or len(dim_room) != 2
            or not all(isinstance(d, int) and not isinstance(d, bool) for d in dim_room)
            or min(dim_room) < 4
        ):
            raise ConfigError(
                f"SokobanEnv: expected dim_room=(height, width) with both >= 4, got {dim_room!r}."
            )
        if isinstance(num_boxes, bool) or not isinstance(num_boxes, int) or num_boxes < 1:
            raise ConfigError(f"SokobanEnv: expected an int num_boxes >= 1, got {num_boxes!r}.")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ConfigError(
                f"SokobanEnv: expected render_mode in {self.metadata['render_modes']} or None, "
                f"got {render_mode!r}."
            )
        if observation not in _OBSERVATIONS:
            raise ConfigError(
                f"SokobanEnv: expected observation in {sorted(_OBSERVATIONS)}, got {observation!r}."
            )
        self.observation = observation
        self._observe = _OBSERVATIONS[observation]
        self.dim_room = (int(dim_room[0]), int(dim_room[1]))
        self.num_boxes = int(num_boxes)
        self.render_mode = render_mode
        self.step_penalty = float(step_penalty)
        self.box_reward = float(box_reward)
        self.finish_reward = float(finish_reward)
        h, w = self.dim_room
        channels = 3 if observation == "rgb" else len(CELL_NAMES)
        self.observation_space = spaces.Box(0.0, 1.0, (h, w, channels), np.float32)
        self.action_space = spaces.Discrete(8)
        self._grid = np.zeros(self.dim_room, np.int64)
        self._targets: frozenset[tuple[int, int]] = frozenset()
        self._boxes: set[tuple[int, int]] = set()
        self._player = (1, 1)

    @property
    def room(self) -> Room:
        """The current state as a :class:`Room`."""
        h, w = self.dim_room
        rows, cols = np.nonzero(self._grid == _WALL)
        walls = frozenset(zip(rows.tolist(), cols.tolist(), strict=True))
        return Room(h, w, walls, self._targets, frozenset(self._boxes), self._player)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode in a new random room (or ``options["room"]``).

        Args:
            seed: Seeds the room generator; the same seed gives the same room.
            options: Optional ``{"room": Room}`` to start from a fixed room.

        Returns:
            ``(obs, info)``: obs ``(H, W, 3)`` (or ``(H, W, 7)`` one-hot) float32, info as in
            :meth:`step`.
        """
        super().reset(seed=seed)
        room = (options or {}).get("room")
        if room is None:
            room = generate_room(*self.dim_room, self.num_boxes, self.np_random)
        else:
            self._check_room(room)
        grid = np.full(self.dim_room, _FLOOR, np.int64)
        for cell in room.walls:
            grid[cell] = _WALL
        for cell in room.targets:
            grid[cell] = _TARGET
        self._grid = grid
        self._targets = room.targets
        self._boxes = set(room.boxes)
        for cell in self._boxes:
            grid[cell] = _BOX_ON_TARGET if cell in self._targets else _BOX
        self._player = room.player
        grid[self._player] = _PLAYER_ON_TARGET if self._player in self._targets else _PLAYER
        return self._observe(grid), self._info()

    def _check_room(self, room: Any) -> None:
        """Raise :class:`ConfigError` unless ``room`` is one this env can play (see the class)."""
        who = "SokobanEnv.reset: expected options['room'] to be"
        if not isinstance(room, Room) or (room.height, room.width) != self.dim_room:
            raise ConfigError(f"{who} a Room of size {self.dim_room}, got {room!r}.")
        if not len(room.boxes) == len(room.targets) == self.num_boxes:
            raise ConfigError(
                f"{who} a room with num_boxes={self.num_boxes} boxes and as many targets, got "
                f"{len(room.boxes)} boxes and {len(room.targets)} targets; build the env with "
                f"num_boxes={len(room.boxes)} for this room."
            )
        h, w = self.dim_room
        border = {(r, c) for r in range(h) for c in range(w) if r in (0, h - 1) or c in (0, w - 1)}
        if not border <= room.walls:
            raise ConfigError(
                f"{who} a room with a wall border, got no wall at {sorted(border - room.walls)}."
            )
        cells = {"player": [room.player], "box": sorted(room.boxes), "target": sorted(room.targets)}
        for name, where in cells.items():
            for r, c in where:
                if not (0 <= r < h and 0 <= c < w) or (r, c) in room.walls:
                    raise ConfigError(
                        f"{who} a room with every {name} on a floor cell inside the walls, got "
                        f"a {name} at {(r, c)}."
                    )
        if room.player in room.boxes:
            raise ConfigError(
                f"{who} a room whose player is not on a box, got both at {room.player}."
            )

    def _free(self, cell: tuple[int, int]) -> bool:
        return self._grid[cell] in (_FLOOR, _TARGET)

    def _set(self, cell: tuple[int, int], code_off: int, code_on: int) -> None:
        self._grid[cell] = code_on if cell in self._targets else code_off

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Move or push.

        Args:
            action: An integer in ``[0, 8)`` (see :data:`ACTION_NAMES`).

        Returns:
            ``(obs, reward, terminated, truncated, info)``; ``terminated`` when every box is on a
            target, ``truncated`` is always ``False`` (the registered ids add a ``TimeLimit``);
            info holds ``boxes_on_target`` (int), ``success`` (0.0 or 1.0, the pbrl-gym
            convention) and ``is_success`` (bool, Stable-Baselines3's).
        """
        if not self.action_space.contains(action):
            raise SpaceError(f"SokobanEnv.step: expected an action in [0, 8), got {action!r}.")
        a = int(action)
        dr, dc = DIRECTIONS[a % 4]
        pr, pc = self._player
        nxt = (pr + dr, pc + dc)
        reward = self.step_penalty
        moved = False
        if self._free(nxt):
            moved = True
        elif a >= 4 and nxt in self._boxes:
            beyond = (pr + 2 * dr, pc + 2 * dc)
            if self._free(beyond):
                self._boxes.discard(nxt)
                self._boxes.add(beyond)
                self._set(beyond, _BOX, _BOX_ON_TARGET)
                reward += self.box_reward * ((beyond in self._targets) - (nxt in self._targets))
                moved = True
        if moved:
            self._set(self._player, _FLOOR, _TARGET)
            self._set(nxt, _PLAYER, _PLAYER_ON_TARGET)
            self._player = nxt
        terminated = self._boxes == self._targets
        if terminated:
            reward += self.finish_reward
        return self._observe(self._grid), float(reward), bool(terminated), False, self._info()

    def _info(self) -> dict[str, Any]:
        on = len(self._boxes & self._targets)
        solved = on == self.num_boxes
        return {"boxes_on_target": on, "success": float(solved), "is_success": solved}

    def render(self) -> np.ndarray | None:
        """Draw the room as ``(16 H, 16 W, 3)`` uint8 when ``render_mode == "rgb_array"``."""
        if self.render_mode is None:
            gym.logger.warn(
                "SokobanEnv.render: called without a render_mode; "
                'pass render_mode="rgb_array" to gym.make.'
            )
            return None
        return render_frame(self._grid)
