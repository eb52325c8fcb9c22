"""Drawing Sokoban grids: the one-pixel-per-cell observation and the human-readable frame.

Both views map the integer cell codes of :data:`CELL_NAMES` through a lookup table, so drawing
is a single fancy-indexing operation.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "CELL_NAMES",
    "OBS_COLORS",
    "observation_image",
    "one_hot_observation",
    "render_frame",
    "TILE_SIZE",
]

#: Cell codes, in the order of their integer value (the gym-sokoban convention plus code 6).
CELL_NAMES: tuple[str, ...] = (
    "wall",
    "floor",
    "target",
    "box_on_target",
    "box",
    "player",
    "player_on_target",
)

#: One RGB colour per cell code, divided by 255 (gym-sokoban's ``tiny_rgb_array`` palette).
OBS_COLORS: np.ndarray = (
    np.array(
        [
            [0, 0, 0],
            [243, 248, 238],
            [254, 126, 125],
            [254, 95, 56],
            [142, 121, 56],
            [160, 212, 56],
            [219, 212, 56],
        ],
        dtype=np.float32,
    )
    / 255.0
)

#: Side of one cell in :func:`render_frame`, in pixels.
TILE_SIZE = 16


def _tiles(size: int) -> np.ndarray:
    """Build one ``(size, size, 3)`` uint8 tile per cell code."""
    yy, xx = np.mgrid[0:size, 0:size]
    centre = (size - 1) / 2.0
    radius = np.hypot(yy - centre, xx - centre)

    floor = np.empty((size, size, 3), np.uint8)
    floor[:] = (236, 232, 222)
    floor[(yy == size - 1) | (xx == size - 1)] = (214, 208, 196)

    wall = np.empty((size, size, 3), np.uint8)
    wall[:] = (96, 64, 52)
    mortar = (yy % (size // 2) == 0) | ((xx + (yy // (size // 2)) * (size // 2)) % size == 0)
    wall[mortar] = (60, 40, 34)

    target = floor.copy()
    ring = (radius > size * 0.22) & (radius < size * 0.36)
    target[ring] = (220, 40, 40)

    def box_on(base: np.ndarray, fill: tuple[int, int, int]) -> np.ndarray:
        tile = base.copy()
        inner = (yy >= 2) & (xx >= 2) & (yy < size - 2) & (xx < size - 2)
        tile[inner] = fill
        edge = inner & ((yy < 4) | (xx < 4) | (yy >= size - 4) | (xx >= size - 4))
        tile[edge] = (90, 60, 20)
        cross = inner & ((np.abs(yy - xx) < 1.0) | (np.abs(yy + xx - (size - 1)) < 1.0))
        tile[cross] = (90, 60, 20)
        return tile

    box = box_on(floor, (200, 150, 60))
    box_target = box_on(floor, (80, 190, 80))

    def player_on(base: np.ndarray) -> np.ndarray:
        tile = base.copy()
        tile[radius < size * 0.3] = (40, 90, 220)
        tile[(radius < size * 0.12) & (yy < centre)] = (250, 250, 250)
        return tile

    return np.stack(
        [wall, floor, target, box_target, box, player_on(floor), player_on(target)]
    ).astype(np.uint8)


_TILES = _tiles(TILE_SIZE)


def observation_image(grid: np.ndarray) -> np.ndarray:
    """Map cell codes to the normalised one-pixel-per-cell observation.

    Args:
        grid: ``(H, W)`` integer cell codes.

    Returns:
        ``(H, W, 3)`` float32 image in ``[0, 1]``.

    Example:
        >>> observation_image(np.array([[0, 1]])).shape
        (1, 2, 3)
    """
    return OBS_COLORS[grid]


def one_hot_observation(grid: np.ndarray) -> np.ndarray:
    """Map cell codes to one channel per cell content (the order of :data:`CELL_NAMES`).

    Args:
        grid: ``(H, W)`` integer cell codes.

    Returns:
        ``(H, W, 7)`` float32, 1 in the channel of each cell's content and 0 elsewhere.

    Example:
        >>> one_hot_observation(np.array([[0, 5]]))[0, 1].tolist()
        [0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0]
    """
    return _ONE_HOT[grid]


_ONE_HOT = np.eye(len(CELL_NAMES), dtype=np.float32)


def render_frame(grid: np.ndarray) -> np.ndarray:
    """Draw cell codes as an RGB frame for people (videos, labelling clips).

    Args:
        grid: ``(H, W)`` integer cell codes.

    Returns:
        ``(H * TILE_SIZE, W * TILE_SIZE, 3)`` uint8 image.

    Example:
        >>> render_frame(np.zeros((5, 5), np.int64)).shape
        (80, 80, 3)
    """
    h, w = grid.shape
    tiles = _TILES[grid]  # (H, W, T, T, 3)
    return tiles.transpose(0, 2, 1, 3, 4).reshape(h * TILE_SIZE, w * TILE_SIZE, 3)
