"""A scripted solver that builds a task's blueprint from a reset start, to show the tasks
solvable and to give their best return.

It places the level-0 blueprint blocks, then each slope (lift it, carry it to the body cell,
turn it until its foot points the blueprint's way, drop, unfold), then the upper blocks, which
the car carries up the ramp. When a stage gets stuck (a loaded car drives under nothing, so
placed parts and loose objects can wall a cell off) it backtracks: each part may come from any
loose object, nearest first, the ground blocks may go in any order, and the slopes before
them. Every drive is a breadth-first search over the car's poses under the real dynamics
(:meth:`Site.apply`), so a plan is a sequence of env actions.

It builds every random start of seeds 0-1999 of the three tasks and CraftEnv's fixed layouts,
but it is not a complete planner: a :class:`~pbrl_gym.errors.ConfigError` from it does not
prove a start unsolvable. A plan is not always the shortest; with this reward (no step cost)
every complete build has the same return, :func:`best_return`.

Example:
    >>> from pbrl_gym.envs.craft.env import CraftEnv
    >>> env = CraftEnv("StripShaped")
    >>> _ = env.reset(seed=0)
    >>> plan = solve(env.site, env.task)
    >>> total = sum(env.step(a)[1] for a in plan)
    >>> total == best_return(env.task)
    True
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Iterator
from itertools import permutations

from pbrl_gym.envs.craft.blueprints import Task
from pbrl_gym.envs.craft.dynamics import (
    BACK,
    BLOCK,
    BODY,
    DIRECTIONS,
    DROP,
    EMPTY,
    FOLDED,
    FORWARD,
    LEFT,
    LIFT,
    RIGHT,
    ROTATE_LEFT,
    UNFOLD,
    Site,
)
from pbrl_gym.errors import ConfigError

__all__ = ["solve", "best_return", "drive"]

_MOVES = (FORWARD, BACK, LEFT, RIGHT)
Pose = tuple[int, int, int, bool]


def best_return(task: Task, part_reward: float = 1.0, complete_reward: float = 8.0) -> float:
    """Return of a complete build from a start with no part in place: ``parts + complete``."""
    return part_reward * task.num_parts + complete_reward


def drive(site: Site, goal: Callable[[Site], bool]) -> list[int] | None:
    """Shortest move sequence after which ``goal(site)`` holds, or ``None``; ``site`` moves."""
    start: Pose = (site.x, site.y, site.z, site.on_ramp)
    parent: dict[Pose, tuple[Pose, int] | None] = {start: None}
    queue = deque([start])
    found: Pose | None = None
    while queue:
        pose = queue.popleft()
        site.x, site.y, site.z, site.on_ramp = pose
        if goal(site):
            found = pose
            break
        for a in _MOVES:
            site.x, site.y, site.z, site.on_ramp = pose
            if site.apply(a):
                nxt = (site.x, site.y, site.z, site.on_ramp)
                if nxt not in parent:
                    parent[nxt] = (pose, a)
                    queue.append(nxt)
    if found is None:
        site.x, site.y, site.z, site.on_ramp = start
        return None
    site.x, site.y, site.z, site.on_ramp = found
    actions: list[int] = []
    node = parent[found]
    while node is not None:
        actions.append(node[1])
        node = parent[node[0]]
    return actions[::-1]


Cell = tuple[int, int, int]
Job = tuple[int, Cell, int]  # (kind carried, cell it goes to, direction of a slope's foot)


def _arrivals(
    site: Site, kind: int, keep: set[Cell], cell: Cell
) -> Iterator[tuple[Site, list[int]]]:
    """Each way to lift a loose object of ``kind`` (not in ``keep``) and drive it to ``cell``,
    nearest object first: ``(the site on arrival, the actions)``. A loaded car drives under
    nothing, so a nearer object may be walled in where a farther one is not."""

    def at(target: Cell) -> Callable[[Site], bool]:
        return lambda s: not s.on_ramp and (s.x, s.y, s.z) == target

    routes = []
    for x, y, z in zip(*(site.cells == kind).nonzero(), strict=True):
        obj = (int(x), int(y), int(z))
        if obj in keep or not site.free_above(*obj):
            continue
        trial = site.copy()
        moves = drive(trial, at(obj))
        if moves is not None:
            routes.append((len(moves), obj, moves, trial))
    for _, _, moves, trial in sorted(routes, key=lambda r: r[:2]):
        trial.apply(LIFT)
        more = drive(trial, at(cell))
        if more is not None:
            yield trial, [*moves, LIFT, *more]


def _place(site: Site, job: Job) -> list[int] | None:
    """Put the carried object down at the car's cell (a slope turned to ``job``'s direction and
    unfolded); ``None`` if the dynamics refuse."""
    kind, cell, d = job
    actions = [ROTATE_LEFT] * ((d - site.load_dir) % 4) if kind == FOLDED else []
    actions += [DROP, UNFOLD] if kind == FOLDED else [DROP]
    for a in actions:
        if not site.apply(a):
            return None
    return actions if kind == BLOCK or site.cells[cell] == BODY else None


def _search(site: Site, jobs: list[Job], placed: set[Cell]) -> list[int] | None:
    """Actions that carry out ``jobs`` in order from ``site``, backtracking over which loose
    object each job takes; ``None`` if there are none."""
    if not jobs:
        return []
    job = jobs[0]
    kind, cell, _ = job
    for trial, actions in _arrivals(site, kind, placed if kind == BLOCK else set(), cell):
        finish = _place(trial, job)
        if finish is None:
            continue
        rest = _search(trial, jobs[1:], placed | {cell} if kind == BLOCK else placed)
        if rest is not None:
            return actions + finish + rest
    return None


def solve(site: Site, task: Task) -> list[int]:
    """A sequence of actions that completes ``task``'s blueprint from ``site`` (not changed).

    Args:
        site: The start state; the car must carry nothing and no blueprint part be in place.
        task: The task whose blueprint to build.

    Returns:
        Action indices; stepping a :class:`CraftEnv` through them from ``site`` terminates it.

    Raises:
        ConfigError: if the start is not one this solver handles (a load, parts in place) or
            no order of its stages builds the blueprint from it.
    """
    if site.load != EMPTY or site.on_ramp or site.parts_built(task):
        raise ConfigError(
            "solve: expected a start with an empty car off any ramp and no blueprint part in "
            f"place, got load={site.load}, on_ramp={site.on_ramp}, "
            f"parts_built={site.parts_built(task)}; solve from a reset state."
        )
    slopes: list[Job] = []
    for body, foot in task.slopes:
        slopes.append((FOLDED, body, DIRECTIONS.index((foot[0] - body[0], foot[1] - body[1]))))
    upper = [(BLOCK, c, -1) for c in sorted(task.blocks, key=lambda c: c[2]) if c[2] > 0]
    ground = [c for c in task.blocks if c[2] == 0]
    for order in permutations(ground):
        blocks: list[Job] = [(BLOCK, c, -1) for c in order]
        for jobs in (blocks + slopes + upper, slopes + blocks + upper):
            plan = _search(site.copy(), jobs, set())
            if plan is not None:
                return plan
    raise ConfigError(
        f"solve: no build of {task.name!r} from this start was found (the ground blocks in any "
        "order, before or after the slopes, then the upper blocks; each part from any loose "
        "object). The start may still be solvable by other plans."
    )
