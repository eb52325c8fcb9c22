"""Whole-file writes: a crash mid-write leaves the old file (or none), never half a new one."""

from __future__ import annotations

import os
from typing import Any

import torch

__all__ = ["save_atomic"]


def save_atomic(state: Any, path: str | os.PathLike[str]) -> None:
    """``torch.save(state, path)`` through a temporary file beside ``path``, then replace it."""
    tmp = os.fspath(path) + ".tmp"
    torch.save(state, tmp)
    os.replace(tmp, path)
