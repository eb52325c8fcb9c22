"""The loop state both agent families share: the preference-env check and the checkpoint part."""

from __future__ import annotations

import gymnasium as gym
import pytest

import agents
from agents import STAR, SACTrue
from agents.discrete_agents import STARDQN, DiscreteAgentConfig, DQNConfig, TrueRewardDQN
from agents.registry import CheckpointError
from pbrl_gym.errors import ConfigError

LOOP_KEYS = {
    "algo", "format", "config", "seed", "env_spec", "env_spaces", "entropy_rms", "rng", "num_steps",
    "num_episodes", "reward_learning_started", "reward_scale", "preference",
}  # fmt: skip


def _continuous() -> SACTrue:
    cfg = SACTrue.default_config().scaled((16,), 16, seed_steps=20, pretrain_steps=0)
    return SACTrue(gym.make("Pendulum-v1"), cfg, seed=4)


def _discrete() -> TrueRewardDQN:
    cfg = DiscreteAgentConfig(dqn=DQNConfig(hidden_sizes=(16,), batch_size=16), seed_steps=20)
    return TrueRewardDQN(gym.make("FrozenLake-v1"), cfg, seed=4)


@pytest.mark.parametrize("cls, env_id", [(STAR, "Pendulum-v1"), (STARDQN, "FrozenLake-v1")])
def test_a_learned_reward_agent_without_a_preference_env_is_refused(cls, env_id):
    with pytest.raises(ConfigError, match=rf"{cls.__name__} learns from preferences: expected a "
                       r"pbrl_gym.PreferenceEnv \(with a teacher\), got TimeLimit"):  # fmt: skip
        cls(gym.make(env_id))


@pytest.mark.parametrize("build", [_continuous, _discrete])
def test_both_families_checkpoint_and_restore_the_same_loop_state(build):
    agent = build()
    agent.learn(60)
    state = agent.state_dict()
    assert LOOP_KEYS <= set(state) and state["num_steps"] == 60 and state["preference"] is None
    fresh = build()
    fresh.load_state_dict(state)
    assert (fresh.num_steps, fresh.num_episodes) == (agent.num_steps, agent.num_episodes)
    assert fresh.rng.random() == agent.rng.random()  # the generator goes on where it stopped
    # The resumed run starts a new episode, seeded from the episode count.
    assert fresh._obs is None and fresh._reset_seed == 4 + 1 + agent.num_episodes


@pytest.mark.parametrize(
    "build, other",
    [(_continuous, "MountainCarContinuous-v0"), (_discrete, "CliffWalking-v1")],
)
def test_both_families_refuse_a_checkpoint_for_an_env_of_other_spaces(build, other, tmp_path):
    agent = build()
    agent.save(tmp_path / "a.pt")
    with pytest.raises(CheckpointError, match=rf"the env given, {other}, has observations"):
        agents.load(tmp_path / "a.pt", env=gym.make(other))
