"""Sokoban, the box-pushing puzzle of the STAR paper's discrete experiments (Appendix D.1)."""

from __future__ import annotations

from pbrl_gym.envs.sokoban.env import ACTION_NAMES, SokobanEnv
from pbrl_gym.envs.sokoban.generator import Room, generate_room
from pbrl_gym.envs.sokoban.solver import solve

__all__ = ["ACTION_NAMES", "Room", "SokobanEnv", "generate_room", "solve"]
