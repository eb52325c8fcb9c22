"""Pictures of a construction site: one top-down panel per level, side by side.

Panel ``k`` shows what is at level ``k``: blocks (brown), folded slopes (yellow), slope bodies
(orange) and feet (pale yellow), each slope with a dark bar on the side its foot points to; a
floor the car can drive on (light) or no floor (dark); the blueprint's cells of that level as
magenta corners; and the car, drawn inside its cell's rim so that what it stands under stays
visible around it. The ``y`` axis points up in each panel.

The car: blue (dark blue on a ramp) with a white mark on its heading; a load is a square of its
colour in the middle, a carried slope with a dark bar on the side its foot will point to. When
the car is under 4 pixels wide (the 4-pixel observation tiles: a 2 x 2 car) the load's colour
fills the car instead (darker on a ramp), and for a carried slope the white mark shows the
slope's direction rather than the heading, which no rule of the dynamics reads. Distinct states
therefore give distinct pictures, up to the heading of a car carrying a slope.

Example:
    >>> from pbrl_gym.envs.craft.blueprints import TASKS
    >>> from pbrl_gym.envs.craft.dynamics import Site
    >>> task = TASKS["StripShaped"]
    >>> site = Site.from_layout(task, blocks=[(1, 0)], slopes=[], car=(0, 0, 0))
    >>> render_site(site, task, tile=8).shape
    (32, 104, 3)
"""

from __future__ import annotations

import numpy as np

from pbrl_gym.envs.craft.blueprints import Task
from pbrl_gym.envs.craft.dynamics import BLOCK, BODY, FOLDED, FOOT, Site

__all__ = ["render_site", "panel_shape"]

_FLOOR = np.array([200, 200, 190], np.uint8)
_VOID = np.array([40, 40, 48], np.uint8)
_COLORS = {
    BLOCK: np.array([150, 90, 40], np.uint8),
    FOLDED: np.array([230, 200, 40], np.uint8),
    BODY: np.array([240, 130, 30], np.uint8),
    FOOT: np.array([250, 230, 150], np.uint8),
}
_LOAD = {BLOCK: _COLORS[BLOCK], FOLDED: _COLORS[FOLDED]}
_PALETTE = np.stack([_VOID] + [_COLORS[k] for k in (BLOCK, FOLDED, BODY, FOOT)])
_GOAL = np.array([220, 0, 200], np.uint8)
_CAR = np.array([30, 90, 230], np.uint8)
_CAR_RAMP = np.array([10, 40, 120], np.uint8)
_SMALL_LOAD = {  # (load, on a ramp) -> the colour of a car under 4 pixels wide
    (BLOCK, False): _COLORS[BLOCK],
    (BLOCK, True): np.array([90, 55, 25], np.uint8),
    (FOLDED, False): _COLORS[FOLDED],
    (FOLDED, True): np.array([140, 120, 25], np.uint8),
}
_MARK = np.array([255, 255, 255], np.uint8)
_BAR = np.array([60, 30, 10], np.uint8)
_GAP = np.array([255, 255, 255], np.uint8)


def panel_shape(task: Task, tile: int, gap: int | None = None) -> tuple[int, int, int]:
    """``(height, width, 3)`` of :func:`render_site`'s picture for ``task``."""
    w, length, levels = task.size
    g = max(1, tile // 2) if gap is None else gap
    return length * tile, levels * w * tile + (levels - 1) * g, 3


def _goal_cells(task: Task) -> dict[tuple[int, int, int], int]:
    goal = {c: BLOCK for c in task.blocks}
    for body, foot in task.slopes:
        goal[body], goal[foot] = BODY, FOOT
    return goal


def _side(t: int, d: int, width: int) -> tuple[slice, slice]:
    """Rows and columns of a tile's edge strip on the side of direction ``d`` (y up)."""
    full, lo, hi = slice(0, t), slice(0, width), slice(t - width, t)
    return [(full, hi), (lo, full), (full, lo), (hi, full)][d]


def _corners(t: int, width: int) -> list[tuple[slice, slice]]:
    """Rows and columns of the four corner brackets of a tile's rim."""
    arm = max(width, t // 4)
    near, far = slice(0, arm), slice(t - arm, t)
    lo, hi = slice(0, width), slice(t - width, t)
    return [(r, c) for r in (lo, hi) for c in (near, far)] + [
        (r, c) for c in (lo, hi) for r in (near, far)
    ]


def _draw_car(view: np.ndarray, site: Site) -> None:
    """Draw the car (see the module docstring) into ``view``, its ``(n, n, 3)`` square."""
    n = view.shape[0]
    if n < 4:
        load = _SMALL_LOAD.get((site.load, site.on_ramp))
        view[:] = load if load is not None else (_CAR_RAMP if site.on_ramp else _CAR)
        side = site.load_dir if site.load == FOLDED else site.yaw
        view[_side(n, side, 1)] = _MARK
        return
    view[:] = _CAR_RAMP if site.on_ramp else _CAR
    view[_side(n, site.yaw, max(1, n // 5))] = _MARK
    if site.load:
        m = n // 4
        square = view[m : n - m, m : n - m]
        square[:] = _LOAD[site.load]
        if site.load == FOLDED:
            k = square.shape[0]
            square[_side(k, site.load_dir, max(1, k // 4))] = _BAR


def render_site(site: Site, task: Task, tile: int = 24, gap: int | None = None) -> np.ndarray:
    """Draw ``site`` with ``task``'s blueprint.

    Args:
        site: The state to draw.
        task: Its task (for the blueprint).
        tile: Pixels per cell side.
        gap: Pixels between panels (default ``tile // 2``).

    Returns:
        ``(length * tile, levels * width * tile + (levels - 1) * gap, 3)`` uint8.
    """
    w, length, levels = task.size
    g = max(1, tile // 2) if gap is None else gap
    t = tile
    img = np.empty(panel_shape(task, tile, gap), np.uint8)
    img[:] = _GAP
    border = max(1, t // 8)
    cells, dirs = site.cells, site.dirs
    supported = np.ones(cells.shape, bool)
    supported[:, :, 1:] = cells[:, :, :-1] == BLOCK
    colors = np.where(supported[..., None], _FLOOR, _VOID)  # (w, length, levels, 3)
    colors = np.where((cells > 0)[..., None], _PALETTE[cells], colors)
    for z in range(levels):
        x0 = z * (w * t + g)
        panel = colors[:, ::-1, z].transpose(1, 0, 2)  # rows: y from the top, cols: x
        img[:, x0 : x0 + w * t] = np.repeat(np.repeat(panel, t, axis=0), t, axis=1)

    def view(x: int, y: int, z: int) -> np.ndarray:
        r, c = (length - 1 - y) * t, z * (w * t + g) + x * t
        return img[r : r + t, c : c + t]

    for x, y, z in np.argwhere(dirs >= 0):
        view(x, y, z)[_side(t, int(dirs[x, y, z]), border * 2)] = _BAR
    for x, y, z in _goal_cells(task):
        for part in _corners(t, border):
            view(x, y, z)[part] = _GOAL
    # the car, inside the rim: the rim shows the contents and slope bar of the cell it is under
    x0 = site.z * (w * t + g)
    r, c = (length - 1 - site.y) * t, x0 + site.x * t
    q = max(1, t // 6)
    _draw_car(img[r + q : r + t - q, c + q : c + t - q], site)
    return img
