"""Whole-file writes: a crash mid-write leaves the old file (or none), never half a new one."""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from typing import Any

import torch

__all__ = ["replaced", "save_atomic"]


@contextlib.contextmanager
def replaced(path: str | os.PathLike[str]) -> Iterator[str]:
    """Yield a temporary path beside ``path`` to write; on success it replaces ``path`` whole,
    on an error it is removed and ``path`` is left as it was."""
    tmp = os.fspath(path) + ".tmp"
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def save_atomic(state: Any, path: str | os.PathLike[str]) -> None:
    """``torch.save(state, path)`` through a temporary file beside ``path``, then replace it."""
    with replaced(path) as tmp:
        torch.save(state, tmp)
