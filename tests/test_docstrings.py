"""The ``Example:`` blocks of the public modules run as written."""

from __future__ import annotations

import doctest
import importlib

import pytest

MODULES = [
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


@pytest.mark.parametrize("name", MODULES)
def test_examples_run(name):
    module = importlib.import_module(name)
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS)
    assert result.attempted > 0, f"{name} has no runnable example"
    assert result.failed == 0
