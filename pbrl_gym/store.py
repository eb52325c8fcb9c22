"""Durable storage of labelled preference pairs in one SQLite file.

Each labelled pair (both segments, the label, the time and the teacher's name) is written and
committed (``synchronous=FULL``) before :meth:`PreferenceStore.add` returns, so a process killed
right after a label was acknowledged loses nothing. Pair ids are random 63-bit integers
(:func:`pbrl_gym.pairs.new_pair_ids`), so any number of wrappers and processes can write to one
store at once; SQLite's write lock serialises their transactions (each waits up to
``timeout`` seconds for another's), and a lock serialises the calls of threads sharing one
:class:`PreferenceStore`, so it may be used from any thread. Each write adds the pairs asked
with it to the store's count (:meth:`PreferenceStore.recorded_queries`) in the same transaction,
so writers sharing a store never overwrite each other's count. A store remembers the spaces and
segment length it was made for and refuses an env that differs; a file that is not a store (an
SQLite database of another program, say) is refused before anything in it changes. It is
checked with ``PRAGMA quick_check`` when opened; a
file that cannot be written (read-only file or folder) is opened read-only, so its labels can
still be restored, and adding to it raises :class:`~pbrl_gym.StoreError` (a schema-1 store of
an earlier pbrl-gym must be opened writable once, to be upgraded).

Example:
    >>> import tempfile, os
    >>> path = os.path.join(tempfile.mkdtemp(), "prefs.sqlite")
    >>> store = PreferenceStore(path, "obs=Box(2); act=Box(1)", 2, 1, 5)
    >>> len(store.load())
    0
"""

from __future__ import annotations

import os
import sqlite3
import threading
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from pbrl_gym.errors import StoreError
from pbrl_gym.pairs import PairBatch
from pbrl_gym.spaces import SpaceSignature

__all__ = ["PreferenceStore"]

_SCHEMA_VERSION = "2"
# column name -> PairBatch attribute
_ARRAYS = {
    "obs0": "obs0", "act0": "act0", "absorbing0": "absorbing0", "true0": "true_rewards0",
    "obs1": "obs1", "act1": "act1", "absorbing1": "absorbing1", "true1": "true_rewards1",
}  # fmt: skip
_CREATE_PAIRS = (
    "CREATE TABLE IF NOT EXISTS pairs (seq INTEGER PRIMARY KEY AUTOINCREMENT, "
    "id INTEGER UNIQUE NOT NULL, created REAL, teacher TEXT, label REAL, seg0 INTEGER, "
    "seg1 INTEGER, " + ", ".join(f"{a} BLOB" for a in _ARRAYS) + ")"
)
_CREATE_META = "CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT)"
_STORE_TABLES = {"meta", "pairs", "sqlite_sequence"}


class PreferenceStore:
    """A SQLite file of labelled pairs for one env signature.

    Args:
        path: File to create or open.
        signature: Text describing the env's spaces (see :func:`pbrl_gym.spaces.space_signature`;
            a :class:`~pbrl_gym.spaces.SpaceSignature` also accepts the older texts it carries).
        obs_dim: Observation feature length.
        act_dim: Action feature length.
        segment_length: Steps per segment.
        timeout: Seconds to wait for another writer's transaction.

    Raises:
        StoreError: If the file is not a readable store (an SQLite file of another program is
            left unchanged), is damaged, or was made for other spaces or another segment length.
    """

    def __init__(
        self,
        path: str | Path,
        signature: str,
        obs_dim: int,
        act_dim: int,
        segment_length: int,
        timeout: float = 30.0,
    ) -> None:
        self.path = Path(path)
        self.obs_dim, self.act_dim, self.segment_length = obs_dim, act_dim, segment_length
        self.read_only = False
        self._conn: sqlite3.Connection | None = None
        self._lock = threading.RLock()
        meta = {
            "schema": _SCHEMA_VERSION,
            "signature": str(signature),
            "obs_dim": str(obs_dim),
            "act_dim": str(act_dim),
            "segment_length": str(segment_length),
        }
        accepted = signature.legacy if isinstance(signature, SpaceSignature) else ()
        try:
            self._open(timeout)
            with self._errors("open"):
                self._check_integrity()
                found = self._read_meta()
                if not self.read_only:
                    self._conn_for_writing()
                if not found and not self.read_only:
                    found = self._create(meta)
                elif found.get("schema") == "1" and not self.read_only:
                    self._migrate_v1()
                    found["schema"] = _SCHEMA_VERSION
                elif found.get("schema") == "1":
                    raise StoreError(
                        f"preference store {self.path} was written by an earlier pbrl-gym "
                        "(schema 1) and is read-only, so it cannot be upgraded in place; make "
                        "it writable once, or open a writable copy (the labels are kept)"
                    )
            self._check_meta(found, meta, accepted)
            if "num_queries" not in found and not self.read_only:
                with self._errors("open"), self._transaction():  # a store of an earlier version
                    self._db.execute(
                        "INSERT OR IGNORE INTO meta SELECT 'num_queries', COUNT(*) FROM pairs"
                    )
        except BaseException:
            self.close()
            raise

    # ------------------------------------------------------------------ opening
    def _open(self, timeout: float) -> None:
        p = self.path
        writable = (os.access(p, os.W_OK) and os.access(p.parent, os.W_OK)) if p.exists() else True
        if not p.exists():
            try:
                p.parent.mkdir(parents=True, exist_ok=True)
            except OSError as exc:
                raise StoreError(
                    f"preference store {p}: cannot create its folder ({exc.strerror}); choose a "
                    "path in a writable folder"
                ) from exc
            if not os.access(p.parent, os.W_OK):
                raise StoreError(
                    f"preference store {p}: the folder {p.parent} is not writable, so a new "
                    "store cannot be created there; choose a path in a writable folder"
                )
        with self._errors("open"):
            if writable:
                self._conn = sqlite3.connect(
                    str(p), isolation_level=None, timeout=timeout, check_same_thread=False
                )
            else:
                self.read_only = True
                # mode=ro reads a pending write-ahead log too; a read-only folder cannot hold
                # the log's shared-memory file, and then only immutable=1 opens the file.
                base = p.resolve().as_uri()
                try:
                    self._conn = sqlite3.connect(
                        f"{base}?mode=ro", uri=True, isolation_level=None, check_same_thread=False
                    )
                    self._conn.execute("SELECT COUNT(*) FROM sqlite_master").fetchone()
                except sqlite3.OperationalError:
                    if self._conn is not None:
                        self._conn.close()
                    self._conn = sqlite3.connect(
                        f"{base}?mode=ro&immutable=1",
                        uri=True,
                        isolation_level=None,
                        check_same_thread=False,
                    )

    def _read_meta(self) -> dict[str, str]:
        """The store's metadata; ``{}`` for a new (empty) file. Reads only, so that a file of
        another program is refused before anything in it changes."""
        tables = {
            r[0] for r in self._db.execute("SELECT name FROM sqlite_master WHERE type='table'")
        }
        found: dict[str, str] = {}
        if "meta" in tables:
            found = dict(self._db.execute("SELECT key, value FROM meta").fetchall())
        if "schema" in found:
            return found
        # No store metadata: a new file, or one whose creation by an earlier version stopped
        # before its metadata was written (empty tables of a store only).
        empty = tables <= _STORE_TABLES and not found
        if empty and "pairs" in tables:
            empty = self._db.execute("SELECT COUNT(*) FROM pairs").fetchone()[0] == 0
        if not empty:
            raise StoreError(
                f"preference store {self.path} is an SQLite file of another kind (tables: "
                f"{', '.join(sorted(tables)) or 'none'}; expected a pbrl-gym store with a meta "
                "table holding its schema); it was left unchanged. Choose another store path."
            )
        return {}

    def _conn_for_writing(self) -> None:
        """Write-ahead log and fully synchronous commits (the file is known to be a store)."""
        self._db.execute("PRAGMA journal_mode=WAL")
        self._db.execute("PRAGMA synchronous=FULL")

    def _create(self, meta: dict[str, str]) -> dict[str, str]:
        """Make the tables and write ``meta`` in one transaction; the metadata found instead
        when another process created the store first."""
        with self._transaction():
            self._db.execute(_CREATE_META)
            self._db.execute(_CREATE_PAIRS)
            found = dict(self._db.execute("SELECT key, value FROM meta").fetchall())
            if found:
                return found
            rows = [*meta.items(), ("num_queries", "0")]
            self._db.executemany("INSERT INTO meta VALUES (?, ?)", rows)
        return {**meta, "num_queries": "0"}

    def _check_integrity(self) -> None:
        rows = self._db.execute("PRAGMA quick_check").fetchall()
        if [r[0] for r in rows] != ["ok"]:
            detail = "; ".join(str(r[0]) for r in rows[:3])
            raise StoreError(
                f"preference store {self.path} is damaged (PRAGMA quick_check: {detail}); "
                "restore it from a copy, or export what `sqlite3 FILE .recover` gives"
            )

    def _check_meta(
        self, found: dict[str, str], meta: dict[str, str], accepted: tuple[str, ...]
    ) -> None:
        if self.read_only and not found:
            raise StoreError(
                f"preference store {self.path} is read-only and holds no store metadata; "
                "open a store written by pbrl-gym, or make the file writable"
            )
        if found.get("signature") in accepted:  # written by an earlier version for these spaces
            found = {**found, "signature": meta["signature"]}
        diff = {k: (found.get(k), v) for k, v in meta.items() if found.get(k) != v}
        if diff:
            lines = "\n".join(
                f"  {k}: store has {a!r}, env has {b!r}" for k, (a, b) in diff.items()
            )
            raise StoreError(
                f"preference store {self.path} was made for a different env:\n{lines}\n"
                "Open it with the env it was recorded on, or choose another store path."
            )

    def _migrate_v1(self) -> None:
        """Schema 1 numbered pairs 0, 1, ... as the primary key; schema 2 keeps that order in
        ``seq`` and allows ids from any writer."""
        cols = "id, created, teacher, label, seg0, seg1, " + ", ".join(_ARRAYS)
        with self._transaction():
            self._db.execute("ALTER TABLE pairs RENAME TO pairs_v1")
            self._db.execute(_CREATE_PAIRS)
            self._db.execute(f"INSERT INTO pairs ({cols}) SELECT {cols} FROM pairs_v1 ORDER BY id")
            self._db.execute("DROP TABLE pairs_v1")
            self._db.execute("UPDATE meta SET value = ? WHERE key = 'schema'", (_SCHEMA_VERSION,))

    @property
    def _db(self) -> sqlite3.Connection:
        if self._conn is None:
            raise StoreError(
                f"preference store {self.path} is closed; open a new PreferenceStore (or a new "
                "PreferenceEnv with store=...) to use it again"
            )
        return self._conn

    @contextmanager
    def _errors(self, what: str) -> Iterator[None]:
        """Serialise the calls of threads sharing this store; SQLite errors as StoreError."""
        try:
            with self._lock:
                yield
        except sqlite3.DatabaseError as exc:
            raise StoreError(
                f"preference store {self.path}: cannot {what} it ({exc}); check that the path "
                "is a pbrl-gym store (an SQLite file) and that its folder is writable, or choose "
                "another store path"
            ) from exc

    @contextmanager
    def _transaction(self) -> Iterator[None]:
        self._db.execute("BEGIN IMMEDIATE")
        try:
            yield
        except BaseException:
            self._db.execute("ROLLBACK")
            raise
        self._db.execute("COMMIT")

    # ------------------------------------------------------------------ pairs
    def add(self, batch: PairBatch, asked: int = 0) -> None:
        """Insert and commit labelled pairs, and add ``asked`` to the count of pairs asked, in
        one transaction: either both are recorded or neither is.

        Args:
            batch: Labelled pairs (no NaN label) of this store's shapes; may be empty.
            asked: Pairs asked of a teacher with this write (skipped ones included), added to
                :meth:`recorded_queries`.

        Raises:
            StoreError: A read-only or closed store, an id already stored, or a write failure.
        """
        if self.read_only:
            if not len(batch):
                return  # nothing to keep; a read-only store cannot count the asked pairs
            raise StoreError(
                f"preference store {self.path} is read-only (file or folder not writable): its "
                "labels were restored, but new ones cannot be saved; make it writable or use "
                "another store path"
            )
        rows = []
        for i in range(len(batch)):
            blobs = [np.ascontiguousarray(getattr(batch, a)[i]).tobytes() for a in _ARRAYS.values()]
            rows.append(
                (
                    int(batch.ids[i]), float(batch.times[i]), batch.teachers[i],
                    float(batch.labels[i]), int(batch.segment_ids0[i]),
                    int(batch.segment_ids1[i]), *blobs,
                )
            )  # fmt: skip
        cols = "id, created, teacher, label, seg0, seg1, " + ", ".join(_ARRAYS)
        placeholders = ", ".join("?" * (6 + len(_ARRAYS)))
        try:
            with self._errors("write to"), self._transaction():
                self._db.executemany(f"INSERT INTO pairs ({cols}) VALUES ({placeholders})", rows)
                if asked:
                    self._db.execute(
                        "INSERT INTO meta VALUES ('num_queries', ?) ON CONFLICT(key) DO UPDATE "
                        "SET value = CAST(value AS INTEGER) + CAST(excluded.value AS INTEGER)",
                        (int(asked),),
                    )
        except StoreError as exc:
            cause = exc.__cause__
            if isinstance(cause, sqlite3.IntegrityError) and "UNIQUE" in str(cause):
                raise StoreError(
                    f"preference store {self.path}: a pair of this batch is already stored "
                    "(each pair can be labelled once); query a new batch"
                ) from cause
            raise

    def load(self) -> PairBatch:
        """All stored pairs, in the order they were added.

        Pairs with a non-finite value in a segment (written by older versions) are skipped with
        a warning, so they never reach the reward model.
        """
        cols = ", ".join(_ARRAYS)
        with self._errors("read"):
            rows = self._db.execute(
                f"SELECT id, created, teacher, label, seg0, seg1, {cols} FROM pairs ORDER BY seq"
            ).fetchall()
        t, do, da = self.segment_length, self.obs_dim, self.act_dim
        shapes = {
            "obs0": ((t, do), np.float32), "act0": ((t, da), np.float32),
            "absorbing0": ((t,), bool), "true0": ((t,), np.float32),
            "obs1": ((t, do), np.float32), "act1": ((t, da), np.float32),
            "absorbing1": ((t,), bool), "true1": ((t,), np.float32),
        }  # fmt: skip
        out: dict[str, np.ndarray] = {}
        for j, (col, attr) in enumerate(_ARRAYS.items()):
            shape, dtype = shapes[col]
            try:
                out[attr] = (
                    np.stack([np.frombuffer(r[6 + j], dtype=dtype).reshape(shape) for r in rows])
                    if rows
                    else np.zeros((0, *shape), dtype=dtype)
                )
            except ValueError as exc:
                raise StoreError(
                    f"preference store {self.path}: a stored {col} does not have the shape "
                    f"{shape} this store was made for ({exc}); the file was written by another "
                    "program or damaged"
                ) from exc
        batch = PairBatch(
            ids=np.array([r[0] for r in rows], dtype=np.int64),
            times=np.array([r[1] for r in rows], dtype=np.float64),
            teachers=tuple(r[2] for r in rows),
            labels=np.array([r[3] for r in rows], dtype=np.float64),
            segment_ids0=np.array([r[4] for r in rows], dtype=np.int64),
            segment_ids1=np.array([r[5] for r in rows], dtype=np.int64),
            **out,
        )
        finite = np.ones(len(batch), bool)
        for attr in ("obs0", "act0", "true_rewards0", "obs1", "act1", "true_rewards1"):
            v = getattr(batch, attr)
            finite &= np.isfinite(v.reshape(len(batch), -1)).all(axis=1) if len(batch) else True
        if len(batch) and not finite.all():
            warnings.warn(
                f"preference store {self.path}: skipped {int((~finite).sum())} stored pair(s) "
                "holding non-finite values (NaN or inf); they are kept in the file but never "
                "used for training",
                stacklevel=2,
            )
            batch = batch.select(finite)
        return batch

    def recorded_queries(self) -> int | None:
        """Pairs asked of teachers by every writer of this store so far (skipped ones too, the
        sum of :meth:`add`'s ``asked``), so that a session reopened on it resumes its label
        budget; None for a read-only store of an earlier version, which kept no count."""
        with self._errors("read"):
            row = self._db.execute("SELECT value FROM meta WHERE key = 'num_queries'").fetchone()
        return None if row is None else int(row[0])

    def info(self) -> dict[str, str]:
        """The store's metadata (signature, dims, segment length) and its pair count."""
        with self._errors("read"):
            meta = dict(self._db.execute("SELECT key, value FROM meta").fetchall())
            count = self._db.execute("SELECT COUNT(*) FROM pairs").fetchone()[0]
        return meta | {"pairs": str(count)}

    def __reduce__(self) -> Any:
        raise StoreError(
            f"preference store {self.path}: an open SQLite connection cannot be pickled or "
            "copied; copy or pickle a wrapper made without store=..., or reopen the store path "
            "in the copy"
        )

    def close(self) -> None:
        """Close the connection (idempotent)."""
        with self._lock:
            if self._conn is not None:
                self._conn.close()
                self._conn = None
