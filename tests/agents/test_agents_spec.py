from __future__ import annotations

import pytest

from agents.spec import TrainSpec, preference_config, schedule_for


@pytest.mark.parametrize(
    "preference, window",
    [
        ({"sampler": "recent"}, schedule_for(40_000)["feedback_every"]),
        ({"sampler": "recent", "feedback_every": 1000}, 1000),
        ({"sampler": "recent", "feedback_every": 1000, "recent_window": 300}, 300),
        ({"sampler": "disagreement"}, None),
    ],
)
def test_the_recent_sampler_looks_back_one_interval_of_the_agents_schedule(preference, window):
    cfg = preference_config(TrainSpec(env="Pendulum-v1", steps=40_000, preference=preference))
    assert cfg is not None
    assert cfg.feedback_every is None  # the agent runs the schedule, not the env
    assert cfg.recent_window == window


@pytest.mark.parametrize(
    ("algo", "margin"),
    [("pebble", 0.0), ("pebble-discrete", 0.0), ("star", 0.05), ("star-discrete", 0.05)],
)
def test_a_discrete_agents_name_takes_the_settings_of_its_algorithm(algo, margin):
    # --algo pebble-discrete is PEBBLE on a Discrete env, as --algo pebble there is: no margin
    spec = TrainSpec(env="pbrl/Craft-StripShaped-v0", algo=algo)
    assert preference_config(spec).margin == margin


def test_a_true_reward_discrete_agent_takes_no_preference_settings():
    assert preference_config(TrainSpec(env="pbrl/Craft-StripShaped-v0", algo="dqn-true")) is None
