"""An output folder that may hold an earlier run: find its files, and remove them only when
asked (``--overwrite``), so that two runs' files are never mixed."""

from __future__ import annotations

import os
import shutil
from collections.abc import Callable, Sequence

from pbrl_gym.errors import ConfigError

__all__ = ["COMPANIONS", "replace_earlier_run"]

COMPANIONS = ("-wal", "-shm", "-journal", ".tmp")
"""Suffixes of a run file's companions: SQLite's side files, and the temporary file of an
interrupted whole-file write (:func:`pbrl_gym._files.replaced`)."""


def replace_earlier_run(
    out: str | os.PathLike[str],
    names: Sequence[str],
    overwrite: bool,
    refusal: Callable[[list[str]], str],
) -> list[str]:
    """Remove the files or folders ``names`` (and their :data:`COMPANIONS`, e.g. SQLite's
    ``-wal``) of an earlier run in ``out`` when ``overwrite``; returns the names found. Nothing
    else in ``out`` is touched (a user's ``labels.jsonl.bak`` stays).

    Raises:
        ConfigError: ``refusal(found)`` when some are found and not ``overwrite``.
    """
    found = [n for n in names if os.path.exists(os.path.join(out, n))]
    if found and not overwrite:
        raise ConfigError(refusal(found))
    for name in found:
        for path in (os.path.join(out, name + s) for s in ("", *COMPANIONS)):
            if os.path.isdir(path):
                shutil.rmtree(path)
            elif os.path.exists(path):
                os.remove(path)
    return found
