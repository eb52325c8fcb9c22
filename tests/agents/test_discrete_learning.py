"""Short learning tests of the discrete agents from scripted preferences.

Two-sided LineWorld (tests/helpers.py): each episode the goal lies 6 cells to the left or to the
right (the side is in the observation), every step costs -1 and reaching the goal ends the
episode. The learned reward must make reaching the end worth it (the core's absorbing-state
handling) and the agent must read the side: only then does the greedy policy walk straight to
the goal (return -6) on both sides. Uniformly random actions score about -26, any constant
action -18 on average, and labels flipped by the teacher teach the agent to avoid the goal.
Within the 6000 steps and 200 labels used here STAR learns it on seeds 0-5 and PEBBLE on five
of them (not seed 3); at 3000 steps and 100 labels only about half the seeds did.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch

import pbrl_gym
from agents.discrete_agents import (
    PEBBLEDQN,
    STARDQN,
    DiscreteAgentConfig,
    DQNConfig,
    TrueRewardDQN,
)
from tests.helpers import LineWorld, two_sided_returns

EVAL_SEEDS = range(100, 110)


def _returns(policy, seeds=EVAL_SEEDS):
    return two_sided_returns(policy, seeds, continuous=False)


def _train(cls, eps_mistake=0.0):
    env = pbrl_gym.PreferenceEnv(
        LineWorld(two_sided=True), segment_length=8,
        teacher=pbrl_gym.ScriptedTeacher(eps_mistake=eps_mistake, seed=0),
        queries_per_feedback=20, max_feedback=200, reward_updates=50, seed=0,
    )  # fmt: skip
    cfg = DiscreteAgentConfig(
        dqn=DQNConfig(hidden_sizes=(32, 32), batch_size=32, eps_decay_steps=1500),
        seed_steps=300, pretrain_steps=300, feedback_every=300,
    )  # fmt: skip
    agent = cls(env, cfg, seed=0).learn(6000)
    assert env.num_feedback == 200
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


def _sokoban_solve_rate(policy, rooms=range(100_000, 100_100)):
    env = gym.make("pbrl/Sokoban-Push-5x5-1-v0")
    solved = 0.0
    for seed in rooms:
        obs, _ = env.reset(seed=seed)
        done, info = False, {}
        while not done:
            obs, _, terminated, truncated, info = env.step(policy(obs))
            done = terminated or truncated
        solved += info["success"]
    return solved / len(rooms)


@pytest.mark.slow
def test_dqn_at_gamma_095_solves_more_sokoban_rooms_than_random_play():
    """Push-5x5-1, 60k steps (2-7 minutes), as ``bench_sokoban.py --gamma 0.95`` runs it.

    Random play solves 0.46 of these 100 rooms. This DQN solves 0.72, 0.63 and 0.70 of them at
    seeds 0-2; the same DQN at gamma 0.99 solves 0.34, 0.18 and 0.14.
    """
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    cfg = DiscreteAgentConfig(
        dqn=DQNConfig(hidden_sizes=(128, 128), batch_size=64, gamma=0.95, eps_decay_steps=30_000),
        learned_reward=False, seed_steps=1000, pretrain_steps=0, buffer_size=60_000,
    )  # fmt: skip
    try:
        agent = TrueRewardDQN(gym.make("pbrl/Sokoban-Push-5x5-1-v0"), cfg, seed=0).learn(60_000)
    finally:
        torch.set_num_threads(threads)
    rng = np.random.default_rng(0)
    random_rate = _sokoban_solve_rate(lambda _: int(rng.integers(8)))
    agent_rate = _sokoban_solve_rate(lambda obs: agent.predict(obs, deterministic=False))
    assert random_rate < 0.55
    assert agent_rate >= 0.6
