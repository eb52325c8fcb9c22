"""The ``Example:`` blocks of every module of ``pbrl_gym`` and ``agents`` run as written."""

from __future__ import annotations

import doctest
import importlib
from pathlib import Path

import pytest

import agents
import pbrl_gym

PUBLIC = [
    "pbrl_gym",
    "pbrl_gym.env",
    "pbrl_gym.arguments",
    "pbrl_gym.vector",
    "pbrl_gym.spaces",
    "pbrl_gym.segments",
    "pbrl_gym.store",
    "pbrl_gym.teachers",
    "pbrl_gym.reward_model",
    "pbrl_gym.ensemble",
    "pbrl_gym.inference",
    "pbrl_gym.integrations.sb3",
    "pbrl_gym.config",
    "pbrl_gym.pairs",
    "pbrl_gym.human.annotators",
    "pbrl_gym.human.export",
    "pbrl_gym.human.queue",
    "pbrl_gym.human.replay",
    "pbrl_gym.human.runner",
    "pbrl_gym.human.server",
    "pbrl_gym.human.teacher",
    "pbrl_gym.human.video",
    "agents.spec",
    "agents.common.checkpoint",
    "agents.common.feedback",
    "agents.common.episodes",
    "agents.graph_q_state",
    "pbrl_gym.sweep",
    "pbrl_gym.sweep.cli",
    "pbrl_gym.sweep.progress",
    "pbrl_gym.sweep.runner",
    "pbrl_gym.sweep.recorded",
]
"""Modules that must carry a runnable example (the others are run when they have one)."""


def _all_modules() -> list[str]:
    """Every module file of the two packages (``agents.common`` has no ``__init__``, so the
    files are listed rather than walked with pkgutil)."""
    names = []
    for package in (pbrl_gym, agents):
        root = Path(package.__file__).parent
        for path in root.rglob("*.py"):
            parts = path.relative_to(root.parent).with_suffix("").parts
            names.append(".".join(parts[:-1] if parts[-1] == "__init__" else parts))
    return sorted(names)


ALL = _all_modules()
ROOT = Path(__file__).resolve().parent.parent


def test_the_public_list_names_real_modules():
    assert set(PUBLIC) <= set(ALL) and len(ALL) > 100


@pytest.mark.parametrize("name", ALL)
def test_examples_run(name, tmp_path, monkeypatch):
    monkeypatch.chdir(ROOT)  # examples name the repository's files (examples/sweep.toml)
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))
    module = importlib.import_module(name)
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS)
    if name in PUBLIC:
        assert result.attempted > 0, f"{name} has no runnable example"
    assert result.failed == 0
