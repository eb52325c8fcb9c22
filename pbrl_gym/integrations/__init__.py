"""Glue between pbrl-gym and third-party RL libraries (imported on demand)."""

from __future__ import annotations

__all__: list[str] = []
