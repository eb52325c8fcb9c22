"""Breadth-first Sokoban solver, for tests, benchmarks and scripted demonstrations."""

from __future__ import annotations

from collections import deque

from pbrl_gym.envs.sokoban.generator import DIRECTIONS, Room

__all__ = ["solve"]


def solve(room: Room, max_states: int = 200_000) -> list[int] | None:
    """Find a shortest action sequence (in :class:`SokobanEnv` action indices) solving a room.

    Moves use actions ``0-3`` and pushes use actions ``4-7``, so the plan is valid in the env.

    Args:
        room: The start state.
        max_states: Give up after expanding this many states.

    Returns:
        The list of actions, ``[]`` if the room is already solved, ``None`` if no solution was
        found within ``max_states``.

    Example:
        >>> import numpy as np
        >>> from pbrl_gym.envs.sokoban.generator import generate_room
        >>> plan = solve(generate_room(5, 5, 1, np.random.default_rng(0)))
        >>> plan is not None and len(plan) > 0
        True
    """
    walls, targets = room.walls, room.targets
    start = (room.player, frozenset(room.boxes))
    if start[1] == targets:
        return []
    parent: dict[tuple, tuple[tuple, int] | None] = {start: None}
    queue = deque([start])
    while queue and len(parent) <= max_states:
        state = queue.popleft()
        (pr, pc), boxes = state
        for d, (dr, dc) in enumerate(DIRECTIONS):
            nxt = (pr + dr, pc + dc)
            if nxt in walls:
                continue
            if nxt in boxes:
                beyond = (pr + 2 * dr, pc + 2 * dc)
                if beyond in walls or beyond in boxes:
                    continue
                new_boxes = (boxes - {nxt}) | {beyond}
                action = d + 4
            else:
                new_boxes, action = boxes, d
            child = (nxt, new_boxes)
            if child in parent:
                continue
            parent[child] = (state, action)
            if new_boxes == targets:
                plan = []
                node: tuple | None = child
                while parent[node] is not None:
                    node, act = parent[node]
                    plan.append(act)
                return plan[::-1]
            queue.append(child)
    return None
