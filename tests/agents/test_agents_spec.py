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
