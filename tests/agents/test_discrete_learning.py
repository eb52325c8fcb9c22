"""Short learning tests of the discrete agents from scripted preferences.

Two-sided LineWorld (tests/helpers.py): each episode the goal lies 6 cells to the left or to the
right (the side is in the observation), every step costs -1 and reaching the goal ends the
episode. The learned reward must make reaching the end worth it (the core's absorbing-state
handling) and the agent must read the side: only then does the greedy policy walk straight to
the goal (return -6) on both sides. Uniformly random actions score about -26, any constant
action -18 on average, and labels flipped by the teacher teach the agent to avoid the goal.
Seeds 0-3 all learn it (both agents) within the 3000 steps used here.
"""

from __future__ import annotations

import numpy as np
import pytest

import pbrl_gym
from agents.dqn import PEBBLEDQN, STARDQN, DiscreteAgentConfig, DQNConfig
from tests.helpers import LineWorld, two_sided_returns

EVAL_SEEDS = range(100, 110)


def _returns(policy, seeds=EVAL_SEEDS):
    return two_sided_returns(policy, seeds, continuous=False)


def _train(cls, eps_mistake=0.0):
    env = pbrl_gym.PreferenceEnv(
        LineWorld(two_sided=True), segment_length=8,
        teacher=pbrl_gym.ScriptedTeacher(eps_mistake=eps_mistake, seed=0),
        queries_per_feedback=20, max_feedback=100, reward_updates=50, seed=0,
    )  # fmt: skip
    cfg = DiscreteAgentConfig(
        dqn=DQNConfig(hidden_sizes=(32, 32), batch_size=32, eps_decay_steps=1500),
        seed_steps=300, pretrain_steps=300, feedback_every=300,
    )  # fmt: skip
    agent = cls(env, cfg, seed=0).learn(3000)
    assert env.num_feedback == 100
    return agent


def test_baselines_of_the_task():
    rng = np.random.default_rng(0)
    assert _returns(lambda _: int(rng.integers(2)), range(200)).mean() < -20.0
    for a in (0, 1):
        assert _returns(lambda _, a=a: a).mean() < -12.0


@pytest.mark.parametrize("cls", [STARDQN, PEBBLEDQN])
def test_discrete_agents_learn_to_seek_the_goal_from_preferences(cls):
    agent = _train(cls)
    np.testing.assert_array_equal(_returns(agent.predict), -6.0)


def test_flipped_labels_do_not_learn_the_goal():
    agent = _train(STARDQN, eps_mistake=1.0)
    assert _returns(agent.predict).mean() < -12.0
