"""An output folder that may hold an earlier run: find its files, and remove them only when
asked (``--overwrite``), so that two runs' files are never mixed."""

from __future__ import annotations

import glob
import os
import shutil
from collections.abc import Callable, Sequence

from pbrl_gym.errors import ConfigError

__all__ = ["replace_earlier_run"]


def replace_earlier_run(
    out: str | os.PathLike[str],
    names: Sequence[str],
    overwrite: bool,
    refusal: Callable[[list[str]], str],
) -> list[str]:
    """Remove the files or folders ``names`` (and their ``name*`` companions, e.g. SQLite's
    ``-wal``) of an earlier run in ``out`` when ``overwrite``; returns the names found.

    Raises:
        ConfigError: ``refusal(found)`` when some are found and not ``overwrite``.
    """
    found = [n for n in names if os.path.exists(os.path.join(out, n))]
    if found and not overwrite:
        raise ConfigError(refusal(found))
    for name in found:
        for path in glob.glob(os.path.join(glob.escape(os.fspath(out)), glob.escape(name) + "*")):
            if os.path.isdir(path):
                shutil.rmtree(path)
            else:
                os.remove(path)
    return found
