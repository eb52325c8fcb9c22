"""A Gymnasium-native, pure-NumPy version of the CraftEnv construction tasks of the STAR paper
(Appendix D.2): one smartcar builds a goal blueprint from blocks and slopes on a ``4 x 4``
site with 3 levels (dynamics in :mod:`pbrl_gym.envs.craft.dynamics`).

Actions (``Discrete(11)``, :data:`ACTION_NAMES`): ``0`` lift, ``1`` drop, ``2`` fold, ``3``
unfold, ``4``/``5`` rotate left/right, ``6-9`` move forward (+y), back (-y), left (-x), right
(+x), ``10`` stop. A refused action leaves the state unchanged.

Observation (``observation="grid"``, the default): a float32 vector in ``[0, 1]`` of length
``9 * width * length * levels + 12``, the concatenation of

* ``(width, length, levels, 4)``: one channel per object type (block, folded slope, slope
  body, slope foot), 1 where a cell holds it;
* ``(width, length, levels, 4)``: the direction of the slope in a cell, one-hot;
* ``(width, length, levels)``: the car's cell and level, one-hot;
* the car's heading (4, one-hot), its load (3: none, block, slope), the direction of a carried
  slope (4, one-hot) and whether it is on a ramp (1).

With ``observation="image"`` it is the :func:`~pbrl_gym.envs.craft.render.render_site`
picture at 4 pixels per cell, ``(16, 50, 3)`` float32 divided by 255; distinct states give
distinct pictures, except for the heading of a car carrying a slope, which no rule reads.

Reward (CraftEnv's ``GoalEnv``): the change of the potential
``phi(s) = part_reward * built(s) + complete_reward * [built(s) == parts]``, where ``built``
counts the blueprint cells that hold their part (a block, a slope body, a slope foot; a carried
object counts nowhere). So placing a part gives ``+1``, removing one ``-1``, and the step that
completes the blueprint ``+1 + 8``; the episode then terminates. The registered ids truncate
after 100 steps. From a start with no part in place (every random start) the best return is
``parts + 8`` (12 on all three tasks), the same however many steps it takes.

Example:
    >>> env = CraftEnv("StripShaped")
    >>> obs, info = env.reset(seed=0)
    >>> obs.shape, obs.dtype.name, info["parts_built"]
    ((444,), 'float32', 0)
    >>> obs, reward, terminated, truncated, info = env.step(6)
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from pbrl_gym.envs.craft.blueprints import TASKS, Task
from pbrl_gym.envs.craft.dynamics import ACTION_NAMES, Site
from pbrl_gym.envs.craft.render import panel_shape, render_site
from pbrl_gym.errors import ConfigError, SpaceError

__all__ = ["CraftEnv", "ACTION_NAMES", "observe_grid"]

_OBS_TILE = 4
_LAYOUTS = ("random", "craftenv")


def observe_grid(site: Site) -> np.ndarray:
    """The ``"grid"`` observation of ``site`` (see the module docstring) -> ``(D,)`` float32."""
    cells, dirs = site.cells, site.dirs
    n = cells.size
    obs = np.zeros(9 * n + 12, np.float32)
    occ = obs[: 4 * n].reshape(*cells.shape, 4)
    mask = cells > 0
    occ[mask, cells[mask] - 1] = 1.0
    dir_part = obs[4 * n : 8 * n].reshape(*cells.shape, 4)
    has_dir = dirs >= 0
    dir_part[has_dir, dirs[has_dir]] = 1.0
    car = obs[8 * n : 9 * n].reshape(cells.shape)
    car[site.x, site.y, site.z] = 1.0
    tail = obs[9 * n :]
    tail[site.yaw] = 1.0
    tail[4 + site.load] = 1.0  # none, block, slope (EMPTY, BLOCK, FOLDED)
    if site.load_dir >= 0:
        tail[7 + site.load_dir] = 1.0
    tail[11] = float(site.on_ramp)
    return obs


class CraftEnv(gym.Env[np.ndarray, np.int64]):
    """One CraftEnv construction task with a new random start at every reset.

    Args:
        task: ``"StripShaped"``, ``"BlockShaped"`` or ``"SimpleTwoStory"`` (or a :class:`Task`).
        render_mode: ``None`` or ``"rgb_array"`` (one panel per level, ``tile`` pixels a cell).
        observation: ``"grid"`` (the default) or ``"image"``.
        layout: ``"random"`` (the car anywhere, the loose objects anywhere off the blueprint,
            random headings and slope directions, drawn from the reset seed) or ``"craftenv"``
            (CraftEnv's fixed start layout of the task).
        part_reward: Reward for each blueprint part put in place (its negative for one removed).
        complete_reward: Extra reward when the blueprint is complete.
        tile: Pixels per cell side of :meth:`render`.

    ``reset(options={"site": site})`` starts from a given
    :class:`~pbrl_gym.envs.craft.dynamics.Site`.

    Example:
        >>> env = CraftEnv("SimpleTwoStory", render_mode="rgb_array")
        >>> _ = env.reset(seed=1)
        >>> env.render().shape
        (96, 312, 3)
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 4}

    def __init__(
        self,
        task: str | Task = "StripShaped",
        render_mode: str | None = None,
        observation: str = "grid",
        layout: str = "random",
        part_reward: float = 1.0,
        complete_reward: float = 8.0,
        tile: int = 24,
    ) -> None:
        if isinstance(task, str):
            if task not in TASKS:
                raise ConfigError(
                    f"CraftEnv: expected task in {sorted(TASKS)} or a Task, got {task!r}."
                )
            task = TASKS[task]
        elif not isinstance(task, Task):
            raise ConfigError(
                f"CraftEnv: expected task in {sorted(TASKS)} or a Task, got {type(task).__name__}."
            )
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ConfigError(
                f"CraftEnv: expected render_mode in {self.metadata['render_modes']} or None, "
                f"got {render_mode!r}."
            )
        if observation not in ("grid", "image"):
            raise ConfigError(
                f"CraftEnv: expected observation in ['grid', 'image'], got {observation!r}."
            )
        if layout not in _LAYOUTS:
            raise ConfigError(f"CraftEnv: expected layout in {list(_LAYOUTS)}, got {layout!r}.")
        if layout == "craftenv" and not (task.fixed_blocks or task.fixed_slopes):
            raise ConfigError(
                f"CraftEnv: layout='craftenv' expects a task with a fixed start layout "
                f"(fixed_blocks, fixed_slopes), got task {task.name!r} without one; use "
                "layout='random'."
            )
        if isinstance(tile, bool) or not isinstance(tile, int) or tile < 2:
            raise ConfigError(f"CraftEnv: expected an int tile >= 2 pixels, got {tile!r}.")
        self.task = task
        self.render_mode = render_mode
        self.observation = observation
        self.layout = layout
        self.part_reward = float(part_reward)
        self.complete_reward = float(complete_reward)
        self.tile = int(tile)
        if observation == "grid":
            dim = 9 * int(np.prod(task.size)) + 12
            self.observation_space = spaces.Box(0.0, 1.0, (dim,), np.float32)
        else:
            shape = panel_shape(task, _OBS_TILE, gap=1)
            self.observation_space = spaces.Box(0.0, 1.0, shape, np.float32)
        self.action_space = spaces.Discrete(len(ACTION_NAMES))
        self.site = self._start(np.random.default_rng(0))
        self._built = 0

    def _start(self, rng: np.random.Generator) -> Site:
        task = self.task
        if self.layout == "craftenv":
            return Site.from_layout(task, task.fixed_blocks, task.fixed_slopes, task.fixed_car)
        w, length, _ = task.size
        ground = [(x, y) for x in range(w) for y in range(length)]
        off = [c for c in ground if c not in task.footprint]
        n = task.num_blocks + task.num_slopes
        picks = rng.choice(len(off), size=n, replace=False)
        spots = [off[i] for i in picks]
        blocks = spots[: task.num_blocks]
        slopes = [(x, y, int(rng.integers(4))) for x, y in spots[task.num_blocks :]]
        free = [c for c in ground if c not in spots]
        cx, cy = free[int(rng.integers(len(free)))]
        return Site.from_layout(task, blocks, slopes, (cx, cy, int(rng.integers(4))))

    def _phi(self, built: int) -> float:
        done = built == self.task.num_parts
        return self.part_reward * built + self.complete_reward * float(done)

    def _obs(self) -> np.ndarray:
        if self.observation == "grid":
            return observe_grid(self.site)
        img = render_site(self.site, self.task, tile=_OBS_TILE, gap=1)
        return img.astype(np.float32) / np.float32(255.0)

    def _info(self) -> dict[str, Any]:
        solved = self._built == self.task.num_parts
        return {"parts_built": self._built, "success": float(solved), "is_success": solved}

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode from a random start (or CraftEnv's layout, or ``options["site"]``).

        Args:
            seed: Seeds the start; the same seed gives the same start.
            options: Optional ``{"site": Site}`` to start from a given state (copied).

        Returns:
            ``(obs, info)``, info as in :meth:`step`.
        """
        super().reset(seed=seed)
        site = (options or {}).get("site")
        if site is None:
            self.site = self._start(self.np_random)
        elif not isinstance(site, Site) or site.cells.shape != self.task.size:
            raise ConfigError(
                f"CraftEnv.reset: expected options['site'] to be a Site of size "
                f"{self.task.size}, got {type(site).__name__}."
            )
        else:
            self.site = site.copy()
        self._built = self.site.parts_built(self.task)
        return self._obs(), self._info()

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Carry out one action.

        Args:
            action: An integer in ``[0, 11)`` (see :data:`ACTION_NAMES`).

        Returns:
            ``(obs, reward, terminated, truncated, info)``; ``terminated`` once the blueprint is
            complete, ``truncated`` always ``False`` (the registered ids add a ``TimeLimit``);
            info holds ``parts_built`` (int), ``success`` (0.0 or 1.0) and ``is_success``.
        """
        if not self.action_space.contains(action):
            raise SpaceError(
                f"CraftEnv.step: expected an action in [0, {len(ACTION_NAMES)}), got {action!r}."
            )
        before = self._built
        if self.site.apply(int(action)) and int(action) in (0, 1, 2, 3):
            self._built = self.site.parts_built(self.task)
        reward = self._phi(self._built) - self._phi(before)
        terminated = self._built == self.task.num_parts
        return self._obs(), float(reward), bool(terminated), False, self._info()

    def render(self) -> np.ndarray | None:
        """Draw the site as ``(length * tile, ...)`` uint8 when ``render_mode == "rgb_array"``."""
        if self.render_mode is None:
            gym.logger.warn(
                "CraftEnv.render: called without a render_mode; "
                'pass render_mode="rgb_array" to gym.make.'
            )
            return None
        return render_site(self.site, self.task, tile=self.tile)
