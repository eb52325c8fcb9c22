"""Environments bundled with pbrl-gym (registered with Gymnasium on ``import pbrl_gym``)."""

from __future__ import annotations

__all__: list[str] = []
