"""Durable storage of labelled preference pairs in one SQLite file.

Each labelled pair (both segments, the label, the time and the teacher's name) is written and
committed (``synchronous=FULL``) before :meth:`PreferenceStore.add` returns, so a process killed
right after a label was acknowledged loses nothing. A store remembers the spaces and segment
length it was made for and refuses an env that differs.
"""

from __future__ import annotations

import json
import sqlite3
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pbrl_gym.errors import StoreError

__all__ = ["PreferenceStore", "StoredPairs"]

_SCHEMA_VERSION = "1"
_ARRAYS = ("obs0", "act0", "absorbing0", "true0", "obs1", "act1", "absorbing1", "true1")


@dataclass(frozen=True)
class StoredPairs:
    """Labelled pairs as arrays (``N`` pairs of ``T`` steps).

    Attributes:
        ids: ``(N,)`` int64 pair ids.
        labels: ``(N,)`` float64 probability that segment 1 is preferred.
        obs0, act0, obs1, act1: ``(N, T, dim)`` float32 features.
        absorbing0, absorbing1: ``(N, T)`` bool padding flags.
        true0, true1: ``(N, T)`` float32 true rewards.
        teachers: Name of the teacher of each label.
        times: ``(N,)`` float64 Unix time of each label.
    """

    ids: np.ndarray
    labels: np.ndarray
    obs0: np.ndarray
    act0: np.ndarray
    absorbing0: np.ndarray
    true0: np.ndarray
    obs1: np.ndarray
    act1: np.ndarray
    absorbing1: np.ndarray
    true1: np.ndarray
    teachers: tuple[str, ...]
    times: np.ndarray

    def __len__(self) -> int:
        return int(self.ids.shape[0])


class PreferenceStore:
    """A SQLite file of labelled pairs for one env signature.

    Args:
        path: File to create or open.
        signature: Text describing the env's spaces (see :func:`pbrl_gym.spaces.space_signature`).
        obs_dim: Observation feature length.
        act_dim: Action feature length.
        segment_length: Steps per segment.

    Raises:
        StoreError: If the file was made for other spaces or another segment length.

    Example:
        >>> import tempfile, os
        >>> path = os.path.join(tempfile.mkdtemp(), "prefs.sqlite")
        >>> store = PreferenceStore(path, "obs=Box(2); act=Box(1)", 2, 1, 5)
        >>> len(store.load())
        0
    """

    def __init__(
        self, path: str | Path, signature: str, obs_dim: int, act_dim: int, segment_length: int
    ) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._conn = sqlite3.connect(str(self.path), isolation_level=None)
        self._conn.execute("PRAGMA journal_mode=WAL")
        self._conn.execute("PRAGMA synchronous=FULL")
        self._conn.execute("CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT)")
        self._conn.execute(
            "CREATE TABLE IF NOT EXISTS pairs (id INTEGER PRIMARY KEY, created REAL, "
            "teacher TEXT, label REAL, seg0 INTEGER, seg1 INTEGER, "
            + ", ".join(f"{a} BLOB" for a in _ARRAYS)
            + ")"
        )
        meta = {
            "schema": _SCHEMA_VERSION,
            "signature": signature,
            "obs_dim": str(obs_dim),
            "act_dim": str(act_dim),
            "segment_length": str(segment_length),
        }
        found = dict(self._conn.execute("SELECT key, value FROM meta").fetchall())
        if not found:
            self._conn.execute("BEGIN")
            self._conn.executemany("INSERT INTO meta VALUES (?, ?)", list(meta.items()))
            self._conn.execute("COMMIT")
        else:
            diff = {k: (found.get(k), v) for k, v in meta.items() if found.get(k) != v}
            if diff:
                lines = "\n".join(
                    f"  {k}: store has {a!r}, env has {b!r}" for k, (a, b) in diff.items()
                )
                self._conn.close()
                raise StoreError(
                    f"preference store {self.path} was made for a different env:\n{lines}\n"
                    "Open it with the env it was recorded on, or choose another store path."
                )
        self.obs_dim, self.act_dim, self.segment_length = obs_dim, act_dim, segment_length

    def add(
        self,
        ids: np.ndarray,
        labels: np.ndarray,
        arrays: dict[str, np.ndarray],
        segment_ids: tuple[np.ndarray, np.ndarray],
        teacher: str,
    ) -> None:
        """Insert and commit pairs in one transaction.

        Args:
            ids: ``(k,)`` pair ids.
            labels: ``(k,)`` labels (no NaN).
            arrays: The eight arrays named in :class:`StoredPairs` (``obs0`` ... ``true1``),
                each with leading dimension ``k``.
            segment_ids: Start indices of segments 0 and 1.
            teacher: Who gave the labels.
        """
        now = time.time()
        rows = []
        for i in range(len(ids)):
            blobs = [np.ascontiguousarray(arrays[a][i]).tobytes() for a in _ARRAYS]
            rows.append(
                (
                    int(ids[i]),
                    now,
                    teacher,
                    float(labels[i]),
                    int(segment_ids[0][i]),
                    int(segment_ids[1][i]),
                    *blobs,
                )
            )
        placeholders = ", ".join("?" * (6 + len(_ARRAYS)))
        self._conn.execute("BEGIN IMMEDIATE")
        try:
            self._conn.executemany(f"INSERT INTO pairs VALUES ({placeholders})", rows)
        except BaseException:
            self._conn.execute("ROLLBACK")
            raise
        self._conn.execute("COMMIT")

    def load(self) -> StoredPairs:
        """All stored pairs, oldest first."""
        cols = ", ".join(_ARRAYS)
        rows = self._conn.execute(
            f"SELECT id, created, teacher, label, {cols} FROM pairs ORDER BY id"
        ).fetchall()
        t, do, da = self.segment_length, self.obs_dim, self.act_dim
        shapes = {
            "obs0": ((t, do), np.float32),
            "act0": ((t, da), np.float32),
            "absorbing0": ((t,), bool),
            "true0": ((t,), np.float32),
            "obs1": ((t, do), np.float32),
            "act1": ((t, da), np.float32),
            "absorbing1": ((t,), bool),
            "true1": ((t,), np.float32),
        }
        out: dict[str, np.ndarray] = {}
        for j, name in enumerate(_ARRAYS):
            shape, dtype = shapes[name]
            out[name] = (
                np.stack([np.frombuffer(r[4 + j], dtype=dtype).reshape(shape) for r in rows])
                if rows
                else np.zeros((0, *shape), dtype=dtype)
            )
        return StoredPairs(
            ids=np.array([r[0] for r in rows], dtype=np.int64),
            labels=np.array([r[3] for r in rows], dtype=np.float64),
            teachers=tuple(r[2] for r in rows),
            times=np.array([r[1] for r in rows], dtype=np.float64),
            **out,
        )

    def info(self) -> dict[str, str]:
        """The store's metadata (signature, dims, segment length)."""
        return dict(self._conn.execute("SELECT key, value FROM meta").fetchall()) | {
            "pairs": json.dumps(self._conn.execute("SELECT COUNT(*) FROM pairs").fetchone()[0])
        }

    def close(self) -> None:
        """Close the connection (idempotent)."""
        try:
            self._conn.close()
        except sqlite3.ProgrammingError:
            pass
