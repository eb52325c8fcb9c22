"""The feedback schedule and the queries of :class:`pbrl_gym.session.PreferenceSession`, through
the wrappers that own one (``env.session``)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from pbrl_gym import ConfigError, PreferenceConfig, PreferenceEnv, ScriptedTeacher
from tests.helpers import GenericTestEnv, LineWorld


def test_a_round_with_only_two_complete_segments_asks_their_one_pair():
    # segment_length equal to the time limit: every episode holds exactly one segment
    env = PreferenceEnv(gym.make("Pendulum-v1"), segment_length=200, teacher=ScriptedTeacher(),
                        feedback_every=400, reward_updates=1, seed=0)  # fmt: skip
    env.reset(seed=0)
    for _ in range(400):
        _, _, terminated, truncated, info = env.step(env.action_space.sample())
        if terminated or truncated:
            env.reset()
    assert "reward_update" in info and (env.num_queries, env.num_feedback) == (1, 1)
    # on demand too: two complete segments in one episode give one pair, not a QueryError
    one = PreferenceEnv(GenericTestEnv(max_steps=100), segment_length=10,
                        teacher=ScriptedTeacher(), reward_updates=1, seed=0)  # fmt: skip
    one.reset(seed=0)
    for _ in range(11):
        one.step(one.action_space.sample())
    assert one.request_feedback() is not None and one.num_queries == 1


def test_a_due_round_waits_for_a_second_segment_instead_of_being_dropped():
    env = PreferenceEnv(GenericTestEnv(max_steps=100), segment_length=10, feedback_every=10,
                        teacher=ScriptedTeacher(), reward_updates=1, seed=0)  # fmt: skip
    env.reset(seed=0)
    infos = [env.step(env.action_space.sample())[-1] for _ in range(11)]
    assert "reward_update" not in infos[9]  # step 10: one complete segment, no pair yet
    assert "reward_update" in infos[10] and env.num_queries == 1  # step 11: the round runs


def _recent_env(**kw):
    env = PreferenceEnv(GenericTestEnv(max_steps=1000), segment_length=5, seed=0, **kw)
    env.reset(seed=0)
    for _ in range(400):
        env.step(env.action_space.sample())
    return env


def test_the_recent_sampler_looks_back_recent_window_steps():
    batch = _recent_env(recent_window=50).query(20, sampler="recent")
    assert (batch.segment_ids0 >= 400 - 50).all()  # first segments: the last 50 steps
    assert (batch.segment_ids1 < 350).any()  # second segments: the whole buffer
    # None: feedback_every (the steps since the last round) ...
    every = _recent_env(feedback_every=100, teacher=ScriptedTeacher(), max_feedback=0)
    assert every.session.recent_window == 100
    assert (every.query(20, sampler="recent").segment_ids0 >= 300).all()
    # ... or 5000 steps without one: all 400 recorded steps here
    assert (_recent_env().query(20, sampler="recent").segment_ids0 < 300).any()


@pytest.mark.parametrize("value", [0, -5, 2.5, True, "100"])
def test_recent_window_must_be_none_or_a_positive_int(value):
    with pytest.raises(ConfigError, match=r"recent_window: expected None or an int >= 1; got "):
        PreferenceConfig(recent_window=value)
    assert PreferenceConfig(recent_window=np.int64(7)).recent_window == 7


def _walk(env, actions):
    env.reset(seed=0)
    for a in actions:
        _, _, terminated, truncated, _ = env.step(a)
        if terminated or truncated:
            env.reset(seed=0)


def test_a_windowed_query_swaps_in_a_terminal_segment_only_from_its_window():
    env = PreferenceEnv(LineWorld(goal=4, max_steps=30), segment_length=6, seed=0)
    _walk(env, [1] * 4)  # reaches the goal: the only terminal segments start at steps 0-3
    _walk(env, [0] * 120)  # four time-limited episodes walking away from it
    assert env.session.segments.num_terminal_starts() > 0
    since = env.session.segments.total_steps - 60
    for _ in range(5):
        b = env.session.query(3, sampler="uniform", window=60)
        assert (b.segment_ids0 >= since).all() and (b.segment_ids1 >= since).all()
        assert not (b.absorbing0.any() or b.absorbing1.any())  # none in the window: no swap
    _walk(env, [1] * 4)  # now the window holds terminal segments
    since = env.session.segments.total_steps - 60
    for _ in range(5):
        b = env.session.query(3, sampler="uniform", window=60)
        assert (b.segment_ids0 >= since).all() and (b.segment_ids1 >= since).all()
        assert b.absorbing0.any() or b.absorbing1.any()
        pairs = {tuple(sorted(p)) for p in zip(b.segment_ids0, b.segment_ids1, strict=True)}
        assert len(pairs) == 3 and not (b.segment_ids0 == b.segment_ids1).any()
