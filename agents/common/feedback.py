"""PEBBLE's feedback schedule, shared by the continuous and the discrete agents.

Reward learning starts at ``learn_start`` (after the random and the pre-training steps) with a
first feedback round, and another round follows every ``feedback_every`` steps until the env's
label budget is spent. Agents learn that the reward model changed only through the env's public
:meth:`~pbrl_gym.PreferenceEnv.on_reward_update` hook (where they relabel their memory).

Example:
    >>> schedule = FeedbackSchedule(learn_start=100, feedback_every=50)
    >>> [(t, kind) for t in range(0, 300, 10) if (kind := schedule.step(t))]
    [(100, 'first'), (150, 'round'), (200, 'round'), (250, 'round')]
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

__all__ = ["FeedbackSchedule", "run_feedback"]

Logger = Callable[[str, int, dict[str, float]], None]


class FeedbackSchedule:
    """When feedback rounds are due; :attr:`started` is part of an agent's checkpoint.

    Args:
        learn_start: Step of the first round.
        feedback_every: Steps between rounds after it.
    """

    def __init__(self, learn_start: int, feedback_every: int) -> None:
        self.learn_start = int(learn_start)
        self.feedback_every = int(feedback_every)
        self.started = False
        """True once reward learning has started (the first round was due)."""
        self.trained = False
        """True once a round has trained the reward model (a first round that got no label,
        e.g. every pair skipped or a web round nobody answered yet, leaves it False)."""

    def rounds_before(self, steps: int) -> int:
        """How many rounds fall due in a run of ``steps`` env steps (steps ``0 .. steps - 1``).

        Example:
            >>> FeedbackSchedule(learn_start=100, feedback_every=50).rounds_before(300)
            4
        """
        if steps <= self.learn_start:
            return 0
        return 1 + (steps - 1 - self.learn_start) // self.feedback_every

    def step(self, t: int) -> str | None:
        """``"first"`` for the first due round (marking :attr:`started`), ``"round"`` for a
        later one, None when no round is due at step ``t``."""
        if t < self.learn_start:
            return None
        if not self.started:
            self.started = True
            return "first"
        return "round" if (t - self.learn_start) % self.feedback_every == 0 else None


def run_feedback(
    schedule: FeedbackSchedule,
    pref_env: Any,
    queries: int | None,
    t: int,
    log: Logger,
    on_start: Callable[[], None],
    after_first: Callable[[], dict[str, float]],
    request: Callable[[int | None, str | None], dict[str, Any] | None] | None = None,
    first_sampler: str | None = None,
) -> None:
    """At step ``t``: run the round the schedule says is due and log it as ``"feedback"``.

    Args:
        schedule: The agent's schedule.
        pref_env: The agent's :class:`~pbrl_gym.PreferenceEnv`.
        queries: Pairs per round (None: the env's ``queries_per_feedback``).
        t: The current env step.
        log: The agent's logger.
        on_start: Called once when reward learning starts, before the first round (e.g. PEBBLE's
            critic reset).
        after_first: Called after the first round that trained the reward model (the first
            round, unless it got no label); its info is logged with the round (e.g. the
            critics' warm-up).
        request: ``request(queries, sampler)`` runs one round of ``queries`` labels (default:
            ``pref_env.request_feedback``; an agent that picks its own queries, such as QPA,
            passes its own).
        first_sampler: Sampler of the rounds until one has trained the reward model (PEBBLE's:
            ``"uniform"``: a model that has seen no label has no disagreement worth ranking
            by); None, and every later round: the env's own.
    """
    kind = schedule.step(t)
    if kind is None:
        return
    if kind == "first":
        on_start()
    sampler = None if schedule.trained else first_sampler
    info = (request or pref_env.request_feedback)(queries, sampler)
    if info is None:
        return
    out = {k: float(v) for k, v in info.items() if np.isscalar(v)}
    if not schedule.trained:
        schedule.trained = True
        out.update(after_first())
    out.update(labels=float(pref_env.num_feedback), queries=float(pref_env.num_queries))
    log("feedback", t, out)
