"""Short learning tests: agents trained from scripted preferences beat a random policy.

Random actions score -1220 +- 306 on these Pendulum-v1 evaluation seeds (10 episodes); the
thresholds sit ~1 std above that, which an agent whose reward, critic or actor update is broken
does not reach in 8000 steps (measured: PEBBLE -278). STAR is tested on its SAC backbone
here; on TD3 it is not reliable on Pendulum at this budget (see benchmarks/README.md).
"""

from __future__ import annotations

import dataclasses

import pytest
import torch

from agents import PEBBLE, STAR, evaluate
from agents.common.envs import make_env


@pytest.mark.slow
@pytest.mark.parametrize(
    "cls, backbone, threshold", [(STAR, "sac", -950.0), (PEBBLE, "sac", -600.0)]
)
def test_pendulum_from_preferences_beats_random(cls, backbone, threshold):
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        cfg = cls.default_config().scaled(
            (128, 128), 128, seed_steps=1000, pretrain_steps=1000, feedback_every=1000,
            backbone=backbone,
        )  # fmt: skip
        pref = {"max_feedback": 50, "reward_updates": 100, "segment_length": 50}
        agent = cls(make_env("Pendulum-v1", preference=pref, seed=0), cfg, seed=0)
        agent.learn(8000)
        res = evaluate(agent, make_env("Pendulum-v1"), episodes=10, seed=123)
    finally:
        torch.set_num_threads(threads)
    assert agent.pref_env.num_feedback == 50
    assert res.summary()["eval/return_true"] > threshold
    assert dataclasses.asdict(cfg)["normalize_reward"]
