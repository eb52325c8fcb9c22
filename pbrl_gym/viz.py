"""Rerun recordings of preference-based training (open the ``.rrd`` in the Rerun viewer).

Entity paths (stable, so saved blueprints keep working):

* ``reward/learned`` and ``reward/true``: per env step of evaluation episodes, on the
  ``eval_step`` timeline (consecutive episodes follow each other; the paper's Figure 4).
* ``episode/return_true``, ``episode/return_learned`` (and ``episode/length``,
  ``episode/success`` where defined): per training episode, on the ``step`` timeline.
* ``q/estimate`` and ``q/true_discounted`` (and ``q/learned_discounted``): the critic's
  ``Q_theta(s, pi(s))`` averaged over sampled evaluation states, against the discounted return
  actually obtained from them (Figure 5b), on the ``step`` timeline.
* ``reward_model/accuracy``, ``reward_model/loss``, ``feedback/labels``: per reward update.
* ``train/<name>``: averaged update statistics; ``eval/<name>``: evaluation summaries.

Only per-event data is logged during training (episodes, feedback rounds, periodic update
averages), so recording costs far less than a percent of training time; per-step traces are
sent in one columnar batch per evaluation.

Example:
    >>> import tempfile, os
    >>> path = os.path.join(tempfile.mkdtemp(), "run.rrd")
    >>> with RerunLogger(path) as log:
    ...     log("episode", 1000, {"return_true": 1.0, "return_learned": 0.5})
    ...     log.log_reward_traces(1000, [[0.1, 0.2]], [[1.0, 2.0]])
    >>> os.path.getsize(path) > 0
    True
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from pbrl_gym.errors import ConfigError

__all__ = ["RerunLogger", "EVENT_PATHS"]

# event -> {info key -> entity path}; keys not listed go to "<event>/<key>".
EVENT_PATHS: dict[str, dict[str, str]] = {
    "episode": {
        "return_true": "episode/return_true",
        "return_learned": "episode/return_learned",
        "length": "episode/length",
        "success": "episode/success",
    },
    "feedback": {
        "accuracy": "reward_model/accuracy",
        "loss": "reward_model/loss",
        "labels": "feedback/labels",
        "queries": "feedback/queries",
    },
    "eval": {
        "q/estimate": "q/estimate",
        "q/true_discounted": "q/true_discounted",
        "q/learned_discounted": "q/learned_discounted",
        "q/overestimation_pct": "q/overestimation_pct",
    },
}


class RerunLogger:
    """Write a Rerun recording to ``path``; callable as an agent logger ``(event, step, info)``.

    Args:
        path: Output ``.rrd`` file (its folder is created).
        application_id: Rerun application id shown in the viewer.
        recording_id: Optional recording id (a resumed run passes the original one so the
            viewer merges both files into one recording).
        timeline: Name of the training-step timeline.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        application_id: str = "pbrl-gym",
        recording_id: str | None = None,
        timeline: str = "step",
    ) -> None:
        import rerun as rr

        path = os.fspath(path)
        if not path.endswith(".rrd"):
            raise ConfigError(f"RerunLogger(path={path!r}): expected a path ending in '.rrd'.")
        os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
        self._rr = rr
        self.path, self.timeline = path, timeline
        self.rec = rr.RecordingStream(application_id, recording_id=recording_id)
        self.rec.save(path)
        self._eval_offset = 0  # next free index on the eval_step timeline
        self._closed = False

    @property
    def recording_id(self) -> str:
        return str(self.rec.get_recording_id())

    def log_scalars(self, step: int, values: Mapping[str, float]) -> None:
        """Log ``{entity_path: value}`` at ``step`` of the training timeline."""
        rec, rr = self.rec, self._rr
        rec.set_time(self.timeline, sequence=int(step))
        for path, value in values.items():
            v = float(value)
            if np.isfinite(v):
                rec.log(path, rr.Scalars(v))

    def __call__(self, event: str, step: int, info: Mapping[str, float]) -> None:
        """Agent-logger interface: map an event's info keys to entity paths and log them."""
        paths = EVENT_PATHS.get(event, {})
        values = {}
        for k, v in info.items():
            if isinstance(v, int | float | np.floating | np.integer):
                values[paths.get(k, k if "/" in k else f"{event}/{k}")] = float(v)
        self.log_scalars(step, values)

    def log_reward_traces(
        self,
        step: int,
        rewards_learned: Sequence[Sequence[float]],
        rewards_true: Sequence[Sequence[float]],
    ) -> None:
        """Per-step learned and true rewards of evaluation episodes (Figure 4).

        Args:
            step: Training step the evaluation was run at (logged as ``eval/at_step``).
            rewards_learned: One ``(T_i,)`` array per episode.
            rewards_true: Same shapes.
        """
        rr = self._rr
        learned = np.concatenate([np.asarray(r, np.float64) for r in rewards_learned])
        true = np.concatenate([np.asarray(r, np.float64) for r in rewards_true])
        if learned.shape != true.shape:
            raise ConfigError(
                f"log_reward_traces: learned {learned.shape} and true {true.shape} rewards "
                "must have the same length."
            )
        idx = np.arange(self._eval_offset, self._eval_offset + len(true))
        self._eval_offset += len(true)
        time_col = [rr.TimeColumn("eval_step", sequence=idx)]
        at = np.full(len(true), float(step))
        self.rec.send_columns("reward/true", time_col, rr.Scalars.columns(scalars=true))
        if np.isfinite(learned).all():
            self.rec.send_columns("reward/learned", time_col, rr.Scalars.columns(scalars=learned))
        self.rec.send_columns("eval/at_step", time_col, rr.Scalars.columns(scalars=at))

    def close(self) -> None:
        """Flush and finish the file."""
        if not self._closed:
            self._closed = True
            self.rec.flush()
            self.rec.disconnect()

    def __enter__(self) -> RerunLogger:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()
