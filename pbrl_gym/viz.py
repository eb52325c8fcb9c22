"""Rerun recordings of preference-based training (open the ``.rrd`` in the Rerun viewer).

Entity paths (stable, so saved blueprints keep working):

* ``reward/learned`` and ``reward/true``: per env step of evaluation episodes, on the
  ``eval_step`` timeline (consecutive episodes follow each other; the paper's Figure 4).
* ``episode/return_true``, ``episode/return_learned`` (and ``episode/length``,
  ``episode/success`` where defined): per training episode, on the ``step`` timeline.
* ``q/estimate`` and ``q/true_discounted`` (and ``q/learned_discounted``): the critic's
  ``Q_theta(s, pi(s))`` averaged over sampled evaluation states, against the discounted return
  actually obtained from them (Figure 5b), on the ``step`` timeline; ``q/reference`` is the one
  in the critic's units (the learned return for a learned-reward agent, else the true one).
* ``reward_model/accuracy``, ``reward_model/loss``, ``feedback/labels``: per reward update.
* ``train/<name>``: averaged update statistics; ``eval/<name>``: evaluation summaries.
* ``eval/video``: frames of the first episode of each evaluation (every ``k``-th step), and
  ``feedback/pairs``: a table of each feedback round's labelled pairs (pair id, true segment
  returns, label), both on the ``step`` timeline.

The recording carries a blueprint (:func:`default_blueprint`) that opens on the ``step``
timeline with the paper's pictures: learned and true reward of the evaluation episodes on one
plot (Figure 4), true vs learned episode returns, the critic's estimate vs the true discounted
return (Figure 5b), reward-model accuracy, labels used, the evaluation video and the queried
pairs. Evaluation traces and frames are placed on ``eval_step`` (evaluations back to back, continued
by a resumed run) and on the ``step`` timeline from the step the evaluation ran
at (its ``i``-th env step at ``step + i``), there cut at ``span`` steps, the interval to the
next evaluation, so that two evaluations never overlap.

Only per-event data is logged during training (episodes, feedback rounds, periodic update
averages), and per-step traces are sent in one columnar batch per evaluation; the measured
cost is in ``docs/results.md`` ("What a Rerun recording costs a run").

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

__all__ = ["RerunLogger", "EVENT_PATHS", "default_blueprint"]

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


def default_blueprint() -> Any:
    """The layout a recording opens with (see the module docstring)."""
    import rerun.blueprint as rrb

    plots = rrb.Vertical(
        rrb.TimeSeriesView(
            name="Reward of evaluation episodes: learned vs true (Fig. 4)",
            contents=["/reward/learned", "/reward/true"],
        ),
        rrb.TimeSeriesView(
            name="Episode return: true vs learned",
            contents=["/episode/return_true", "/episode/return_learned"],
        ),
        rrb.TimeSeriesView(
            name="Q estimate vs discounted return, in the critic's units (Fig. 5b)",
            contents=["/q/estimate", "/q/reference"],
        ),
        rrb.Horizontal(
            rrb.TimeSeriesView(name="Reward-model accuracy", contents=["/reward_model/accuracy"]),
            rrb.TimeSeriesView(name="Labels used", contents=["/feedback/labels"]),
        ),
    )
    side = rrb.Vertical(
        rrb.Spatial2DView(name="Evaluation episode", origin="/eval/video"),
        rrb.TextDocumentView(name="Queried pairs and labels", origin="/feedback/pairs"),
    )
    return rrb.Blueprint(
        rrb.Horizontal(plots, side, column_shares=[3, 2]),
        rrb.TimePanel(timeline="step", expanded=False),
        rrb.SelectionPanel(expanded=False),
        rrb.BlueprintPanel(expanded=False),
    )


class RerunLogger:
    """Write a Rerun recording to ``path``; callable as an agent logger ``(event, step, info)``.

    Args:
        path: Output ``.rrd`` file (its folder is created).
        application_id: Rerun application id shown in the viewer.
        recording_id: Optional recording id (a resumed run passes the original one so the
            viewer merges both files into one recording).
        timeline: Name of the training-step timeline.
        eval_offset: First free index of the ``eval_step`` timeline (a resumed run passes
            :attr:`eval_offset` as it was at the checkpoint).
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        application_id: str = "pbrl-gym",
        recording_id: str | None = None,
        timeline: str = "step",
        eval_offset: int = 0,
    ) -> None:
        import rerun as rr

        path = os.fspath(path)
        if not path.endswith(".rrd"):
            raise ConfigError(f"RerunLogger(path={path!r}): expected a path ending in '.rrd'.")
        os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
        self._rr = rr
        self.path, self.timeline = path, timeline
        self.rec = rr.RecordingStream(application_id, recording_id=recording_id)
        self.rec.save(path, default_blueprint=default_blueprint())
        self._eval_offset = int(eval_offset)  # next free index on the eval_step timeline
        self._eval_start = self._eval_offset  # where the last evaluation's traces start
        self._closed = False

    @property
    def recording_id(self) -> str:
        return str(self.rec.get_recording_id())

    @property
    def eval_offset(self) -> int:
        """The next free index of the ``eval_step`` timeline."""
        return self._eval_offset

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
        if event == "eval" and "q/estimate" in info:  # the return in the critic's units
            ref = info.get("q/learned_discounted", info.get("q/true_discounted"))
            if ref is not None:
                values["q/reference"] = float(ref)
        self.log_scalars(step, values)

    def log_reward_traces(
        self,
        step: int,
        rewards_learned: Sequence[Sequence[float]],
        rewards_true: Sequence[Sequence[float]],
        span: int | None = None,
    ) -> None:
        """Per-step learned and true rewards of evaluation episodes (Figure 4).

        Args:
            step: Training step the evaluation was run at (logged as ``eval/at_step``).
            rewards_learned: One ``(T_i,)`` array per episode.
            rewards_true: Same shapes.
            span: Steps of the ``step`` timeline the traces may fill (the interval to the next
                evaluation); the rest is on ``eval_step`` only. None: no limit.
        """
        rr = self._rr
        learned = np.concatenate([np.asarray(r, np.float64) for r in rewards_learned])
        true = np.concatenate([np.asarray(r, np.float64) for r in rewards_true])
        if learned.shape != true.shape:
            raise ConfigError(
                f"log_reward_traces: learned {learned.shape} and true {true.shape} rewards "
                "must have the same length."
            )
        n = len(true)
        idx = np.arange(self._eval_offset, self._eval_offset + n)
        self._eval_start, self._eval_offset = self._eval_offset, self._eval_offset + n
        k = n if span is None else max(0, min(n, int(span)))
        at = np.full(n, float(step))
        for part in (slice(0, k), slice(k, n)):
            if part.stop <= part.start:
                continue
            cols = [rr.TimeColumn("eval_step", sequence=idx[part])]
            if part.start == 0:  # the first `span` steps are on the step timeline too
                cols.append(rr.TimeColumn(self.timeline, sequence=int(step) + np.arange(k)))
            self.rec.send_columns("reward/true", cols, rr.Scalars.columns(scalars=true[part]))
            if np.isfinite(learned).all():
                self.rec.send_columns("reward/learned", cols,
                                      rr.Scalars.columns(scalars=learned[part]))  # fmt: skip
            self.rec.send_columns("eval/at_step", cols, rr.Scalars.columns(scalars=at[part]))

    def log_episode_frames(
        self, step: int, frames: np.ndarray, every: int = 1, span: int | None = None
    ) -> None:
        """Frames of the last evaluation's first episode (logged after its
        :meth:`log_reward_traces`) as JPEG images on ``eval/video``.

        Args:
            step: Training step the evaluation ran at; frame ``j`` is placed at
                ``step + j * every``, and beside the episode's rewards on ``eval_step``.
            frames: ``(F, H, W, 3)`` uint8.
            every: Env steps between two frames.
            span: As in :meth:`log_reward_traces`: later frames are on ``eval_step`` only.
        """
        rr, rec = self._rr, self.rec
        for j, frame in enumerate(np.asarray(frames, np.uint8)):
            t = j * int(every)
            rec.set_time("eval_step", sequence=self._eval_start + t)
            if span is None or t < span:
                rec.set_time(self.timeline, sequence=int(step) + t)
            else:
                rec.disable_timeline(self.timeline)
            rec.log("eval/video", rr.Image(frame).compress(jpeg_quality=80))
        rec.disable_timeline("eval_step")  # later events belong to the step timeline only

    def log_feedback_pairs(
        self,
        step: int,
        pair_ids: np.ndarray,
        true_returns: tuple[np.ndarray, np.ndarray],
        labels: np.ndarray,
        teacher: str = "",
    ) -> None:
        """A markdown table of one feedback round's labelled pairs on ``feedback/pairs``.

        Args:
            step: Training step of the round.
            pair_ids: ``(n,)`` pair ids (their last 8 hex digits are shown).
            true_returns: ``((n,), (n,))`` env-reward sums of the two segments.
            labels: ``(n,)`` probability that the second segment is preferred.
            teacher: Who labelled them.
        """
        names = {0.0: "first", 1.0: "second", 0.5: "equal"}
        rows = [
            f"| {int(i) % 16**8:08x} | {ra:.2f} | {rb:.2f} | {names.get(float(lab), lab)} |"
            for i, ra, rb, lab in zip(pair_ids, *true_returns, labels, strict=True)
        ]
        who = f", {teacher}" if teacher else ""
        text = (
            f"**Feedback round at step {int(step)}** ({len(rows)} pairs{who})"
            "\n\n| pair | true return 1st | true return 2nd | preferred |"
            "\n|---|---|---|---|\n" + "\n".join(rows)
        )
        self.rec.set_time(self.timeline, sequence=int(step))
        self.rec.log("feedback/pairs", self._rr.TextDocument(text, media_type="text/markdown"))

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
