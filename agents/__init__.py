"""Preference-based RL agents built on :mod:`pbrl_gym`."""

from __future__ import annotations

__all__: list[str] = []
