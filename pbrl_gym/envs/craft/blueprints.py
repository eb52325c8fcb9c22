"""The three CraftEnv construction tasks of the STAR paper (Appendix D.2): goal blueprints and
the objects each task starts with.

Coordinates are ``(x, y, level)`` on a ``4 x 4`` site with 3 levels; level 0 rests on the
ground and level ``k`` on a block at level ``k - 1``. The blueprints and the fixed start
layouts are those of CraftEnv's ``blueprint/*_goal.yaml`` and ``*_init.yaml`` files
(``strip_shaped``, ``block_shaped``, ``simple_twolayer``), with CraftEnv's ``z`` lowered by one
and only its first smartcar kept.

Example:
    >>> task = TASKS["StripShaped"]
    >>> task.blocks
    ((3, 0, 0), (3, 1, 0), (3, 2, 0), (3, 3, 0))
    >>> task.num_parts
    4
"""

from __future__ import annotations

from dataclasses import dataclass

from pbrl_gym.errors import ConfigError

__all__ = ["Task", "TASKS", "TASK_NAMES"]

Cell = tuple[int, int, int]


@dataclass(frozen=True)
class Task:
    """One construction task: a goal blueprint and the loose objects of the start layout."""

    name: str
    """Task name, the part of the env id after ``Craft-``."""
    blocks: tuple[Cell, ...]
    """Blueprint cells ``(x, y, level)`` that must hold a block."""
    slopes: tuple[tuple[Cell, Cell], ...] = ()
    """Blueprint slopes as ``(body cell, foot cell)``; the foot is the low end of the ramp."""
    num_blocks: int = 4
    """Loose blocks at the start."""
    num_slopes: int = 0
    """Loose (folded) slopes at the start."""
    fixed_blocks: tuple[tuple[int, int], ...] = ()
    """CraftEnv's start layout: ``(x, y)`` of each block at level 0."""
    fixed_slopes: tuple[tuple[int, int, int], ...] = ()
    """CraftEnv's start layout: ``(x, y, direction)`` of each folded slope at level 0."""
    fixed_car: tuple[int, int, int] = (0, 0, 0)
    """CraftEnv's start layout: the car's ``(x, y, yaw)`` at level 0."""
    size: tuple[int, int, int] = (4, 4, 3)
    """``(width, length, levels)`` of the site."""

    def __post_init__(self) -> None:
        who = f"Task {self.name!r}: expected"
        if len(self.size) != 3 or not all(isinstance(n, int) and n >= 1 for n in self.size):
            raise ConfigError(f"{who} size=(width, length, levels) of ints >= 1, got {self.size}.")
        for name in ("num_blocks", "num_slopes"):
            n = getattr(self, name)
            if isinstance(n, bool) or not isinstance(n, int) or n < 0:
                raise ConfigError(f"{who} an int {name} >= 0, got {n!r}.")
        if not self.blocks and not self.slopes:
            raise ConfigError(f"{who} a blueprint with at least one block or slope, got none.")
        w, length, levels = self.size
        cells = list(self.blocks) + [c for pair in self.slopes for c in pair]
        for cell in cells:
            if len(cell) != 3 or not all(0 <= v < n for v, n in zip(cell, self.size, strict=True)):
                raise ConfigError(
                    f"{who} blueprint cells (x, y, level) inside the size {self.size} "
                    f"(0 <= x < {w}, 0 <= y < {length}, 0 <= level < {levels}), got {cell}."
                )
        if len(set(cells)) != len(cells):
            twice = sorted({c for c in cells if cells.count(c) > 1})
            raise ConfigError(f"{who} one part per blueprint cell, got several at {twice}.")
        for x, y, z in cells:
            if z > 0 and (x, y, z - 1) not in self.blocks:
                raise ConfigError(
                    f"{who} every blueprint part above level 0 to rest on a blueprint block, "
                    f"got {(x, y, z)} with no block at {(x, y, z - 1)}."
                )
        for body, foot in self.slopes:
            dx, dy, dz = (f - b for f, b in zip(foot, body, strict=True))
            if dz != 0 or abs(dx) + abs(dy) != 1:
                raise ConfigError(
                    f"{who} each slope's foot in a cell next to its body on the same level, got "
                    f"body {body} and foot {foot}."
                )
        if self.num_blocks < len(self.blocks) or self.num_slopes < len(self.slopes):
            raise ConfigError(
                f"{who} at least as many loose objects as the blueprint uses "
                f"(num_blocks >= {len(self.blocks)}, num_slopes >= {len(self.slopes)}), got "
                f"num_blocks={self.num_blocks}, num_slopes={self.num_slopes}."
            )
        off = w * length - len(self.footprint)
        if self.num_blocks + self.num_slopes > off:
            raise ConfigError(
                f"{who} the loose objects to fit on the {off} ground cells off the blueprint "
                f"(a random start puts them there), got num_blocks + num_slopes = "
                f"{self.num_blocks + self.num_slopes}."
            )
        self._check_fixed_layout()

    def _check_fixed_layout(self) -> None:
        """CraftEnv's start layout, if given: the task's objects on distinct ground cells."""
        if not self.fixed_blocks and not self.fixed_slopes:
            return
        who = f"Task {self.name!r}: expected"
        if (len(self.fixed_blocks), len(self.fixed_slopes)) != (self.num_blocks, self.num_slopes):
            raise ConfigError(
                f"{who} a fixed layout of num_blocks={self.num_blocks} blocks and "
                f"num_slopes={self.num_slopes} slopes, got {len(self.fixed_blocks)} and "
                f"{len(self.fixed_slopes)}."
            )
        w, length, _ = self.size
        spots = list(self.fixed_blocks) + [s[:2] for s in self.fixed_slopes]
        for x, y in spots + [self.fixed_car[:2]]:
            if not (0 <= x < w and 0 <= y < length):
                raise ConfigError(
                    f"{who} fixed positions on the {w} x {length} ground, got {(x, y)}."
                )
        if len(set(spots)) != len(spots):
            raise ConfigError(f"{who} one fixed object per ground cell, got {spots}.")
        dirs = [s[2] for s in self.fixed_slopes] + [self.fixed_car[2]]
        if not all(d in range(4) for d in dirs):
            raise ConfigError(f"{who} fixed slope directions and car yaw in 0-3, got {dirs}.")

    @property
    def num_parts(self) -> int:
        """Blueprint parts: one per block and two (body and foot) per slope."""
        return len(self.blocks) + 2 * len(self.slopes)

    @property
    def footprint(self) -> frozenset[tuple[int, int]]:
        """Ground cells ``(x, y)`` that the blueprint builds on."""
        cells = {(x, y) for x, y, _ in self.blocks}
        for body, foot in self.slopes:
            cells.update({body[:2], foot[:2]})
        return frozenset(cells)


TASKS: dict[str, Task] = {
    "StripShaped": Task(
        name="StripShaped",
        blocks=((3, 0, 0), (3, 1, 0), (3, 2, 0), (3, 3, 0)),
        fixed_blocks=((1, 0), (2, 1), (1, 2), (2, 3)),
        fixed_car=(1, 1, 0),
    ),
    "BlockShaped": Task(
        name="BlockShaped",
        blocks=((2, 1, 0), (2, 2, 0), (3, 1, 0), (3, 2, 0)),
        fixed_blocks=((1, 1), (1, 2), (3, 0), (3, 3)),
        fixed_car=(1, 0, 0),
    ),
    "SimpleTwoStory": Task(
        name="SimpleTwoStory",
        blocks=((2, 3, 0), (2, 3, 1)),
        slopes=(((2, 2, 0), (2, 1, 0)),),
        num_blocks=2,
        num_slopes=1,
        fixed_blocks=((1, 0), (1, 2)),
        fixed_slopes=((2, 2, 3),),
        fixed_car=(0, 2, 0),
    ),
}

#: Task names in env-id order.
TASK_NAMES: tuple[str, ...] = tuple(TASKS)
