"""Pair payloads and the labels file format (JSONL).

A pair's payload (what the queue keeps per pair) is an ``.npz`` archive of the pair's arrays:
the :class:`~pbrl_gym.pairs.PairBatch` arrays of that one pair (``obs0``, ``act0``, ...) and
the recorded states of its two segments (``states0``, ``states1``).

**Labels file** (``pbrl-gym label RUN_DIR --export FILE``): one JSON object per line and answer::

    {"format": "pbrl-gym-labels/1", "pair": "<32 hex>", "round": 1, "annotator": "ana",
     "choice": "left", "label": 0.0, "time": 1766400000.0,
     "segment_ids": [1200, 5400], "segment_length": 50,
     "obs0": [[...], ...], "act0": [[...], ...], "absorbing0": [false, ...],
     "obs1": ..., "act1": ..., "absorbing1": ..., "true_rewards0": [...], "true_rewards1": [...]}

``choice`` is ``left`` (the first segment preferred, label 0.0), ``right`` (1.0), ``equal`` (0.5)
or ``skip`` (label null, never trained on). ``time`` is Unix seconds. Features are the reward
model's inputs (:class:`~pbrl_gym.spaces.FeatureEncoder`), so a file trains any run of the same
env: ``batch, labels, who = import_labels(path, env); env.give_feedback(batch, labels)``.

Example:
    >>> import numpy as np, tempfile, os
    >>> arrays = {"obs0": np.zeros((1, 3, 2), np.float32)}
    >>> decode_payload(encode_payload(arrays))["obs0"].shape
    (1, 3, 2)
"""

from __future__ import annotations

import io
import json
import math
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from pbrl_gym._files import replaced
from pbrl_gym.errors import ConfigError, FeedbackError
from pbrl_gym.pairs import PairBatch, new_pair_ids

__all__ = [
    "FORMAT",
    "encode_payload",
    "decode_payload",
    "batch_from_payloads",
    "export_labels",
    "import_labels",
]

FORMAT = "pbrl-gym-labels/1"
BATCH_FIELDS = (
    "obs0",
    "act0",
    "obs1",
    "act1",
    "true_rewards0",
    "true_rewards1",
    "absorbing0",
    "absorbing1",
    "segment_ids0",
    "segment_ids1",
)
"""The :class:`~pbrl_gym.pairs.PairBatch` arrays a payload keeps."""
_EXPORTED = ("obs0", "act0", "absorbing0", "obs1", "act1", "absorbing1", "true_rewards0",
             "true_rewards1")  # fmt: skip


def encode_payload(arrays: Mapping[str, np.ndarray]) -> bytes:
    """``{name: array}`` -> ``.npz`` bytes."""
    buf = io.BytesIO()
    np.savez(buf, **{k: np.asarray(v) for k, v in arrays.items()})
    return buf.getvalue()


def decode_payload(data: bytes) -> dict[str, np.ndarray]:
    """Inverse of :func:`encode_payload`."""
    with np.load(io.BytesIO(data), allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def batch_from_payloads(payloads: list[dict[str, np.ndarray]], source: str) -> PairBatch:
    """An unlabelled :class:`~pbrl_gym.pairs.PairBatch` (fresh pair ids) of the pairs whose
    decoded payloads are given, for the session whose batches carry ``source``."""
    arrays = {f: np.concatenate([p[f] for p in payloads]) for f in BATCH_FIELDS}
    return _batch(arrays, source)


def _batch(arrays: dict[str, np.ndarray], source: str) -> PairBatch:
    n = len(arrays["obs0"])
    return PairBatch(
        **arrays, ids=new_pair_ids(n), labels=np.full(n, np.nan), teachers=("",) * n,
        times=np.full(n, np.nan), source=source,
    )  # fmt: skip


def export_labels(queue: Any, path: str | os.PathLike[str]) -> int:
    """Write every answer of ``queue`` (a :class:`~pbrl_gym.human.queue.LabelQueue`) to ``path``.

    The file is written whole through a temporary file beside it (a crash leaves the old file,
    never half a new one).

    Returns:
        The number of lines written.

    Raises:
        ConfigError: ``path`` is the queue's own database (or one of its ``-wal``/``-shm``
            files) or a folder.
    """
    target = Path(path)
    queue_files = [Path(f"{queue.path}{x}") for x in ("", "-wal", "-shm")]
    if target.is_dir() or any(target.resolve() == q.resolve() for q in queue_files):
        raise ConfigError(
            f"export_labels({str(path)!r}): expected a new .jsonl file; that is "
            f"{'a folder' if target.is_dir() else 'the queue database itself'}."
        )
    rows = queue.answers()
    with replaced(target) as tmp, open(tmp, "w", encoding="utf-8") as f:
        for r in rows:
            p = decode_payload(queue.payload(r["key"]))
            line = {
                "format": FORMAT,
                "pair": r["key"],
                "round": r["round"],
                "annotator": r["annotator"],
                "choice": r["choice"],
                "label": None if math.isnan(r["label"]) else r["label"],
                "time": r["time"],
                "segment_ids": [int(p["segment_ids0"][0]), int(p["segment_ids1"][0])],
                "segment_length": int(p["obs0"].shape[1]),
            }
            line |= {k: p[k][0].tolist() for k in _EXPORTED}
            f.write(json.dumps(line) + "\n")
    return len(rows)


def import_labels(
    path: str | os.PathLike[str], env: Any
) -> tuple[PairBatch, np.ndarray, list[str]]:
    """Read a labels file back as a batch to give to ``env`` (same spaces and segment length).

    Args:
        path: A file written by :func:`export_labels`.
        env: The :class:`~pbrl_gym.PreferenceEnv` the labels are for (the batch is made for its
            ``give_feedback``; pairs get fresh ids).

    Returns:
        ``(batch, labels (n,), annotators)``; skipped answers are NaN labels.

    Raises:
        FeedbackError: If a line is not a labels record of this format, names the line.
    """
    rows = []
    with open(path, encoding="utf-8") as f:
        for number, text in enumerate(f, 1):
            if not text.strip():
                continue
            try:
                row = json.loads(text)
            except json.JSONDecodeError as exc:
                raise FeedbackError(f"import_labels({os.fspath(path)!r}): line {number} is not "
                                    f"JSON ({exc.msg}).") from None  # fmt: skip
            if not isinstance(row, dict) or row.get("format") != FORMAT:
                raise FeedbackError(
                    f"import_labels({os.fspath(path)!r}): line {number} is not a {FORMAT} "
                    "record; write the file with export_labels or `pbrl-gym label --export`."
                )
            rows.append(row)
    if not rows:
        raise FeedbackError(f"import_labels({os.fspath(path)!r}): the file holds no labels.")
    arr = {
        "obs0": np.array([r["obs0"] for r in rows], np.float32),
        "act0": np.array([r["act0"] for r in rows], np.float32),
        "obs1": np.array([r["obs1"] for r in rows], np.float32),
        "act1": np.array([r["act1"] for r in rows], np.float32),
        "true_rewards0": np.array([r["true_rewards0"] for r in rows], np.float32),
        "true_rewards1": np.array([r["true_rewards1"] for r in rows], np.float32),
        "absorbing0": np.array([r["absorbing0"] for r in rows], bool),
        "absorbing1": np.array([r["absorbing1"] for r in rows], bool),
        "segment_ids0": np.array([r["segment_ids"][0] for r in rows], np.int64),
        "segment_ids1": np.array([r["segment_ids"][1] for r in rows], np.int64),
    }
    labels = np.array([math.nan if r["label"] is None else r["label"] for r in rows], np.float64)
    return _batch(arr, env.session.source), labels, [r["annotator"] for r in rows]
