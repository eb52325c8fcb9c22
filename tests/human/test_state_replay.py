from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import pbrl_gym  # noqa: F401  (registers Sokoban)
from pbrl_gym.errors import ConfigError, QueryError
from pbrl_gym.human.replay import (
    FrameState,
    GridState,
    MujocoState,
    StepRecorder,
    _fast_mujoco_render,
    restores_state,
    state_adapter,
)


def _run(env, recorder, actions):
    env.reset(seed=3)
    for t, a in enumerate(actions):
        recorder.record(t)
        env.step(a)


def test_mujoco_replay_draws_the_frames_the_env_showed():
    def make_render():
        return gym.make("HalfCheetah-v5", render_mode="rgb_array", width=64, height=64)

    env = gym.make("HalfCheetah-v5")
    adapter = state_adapter(env, make_render)
    assert isinstance(adapter, MujocoState) and adapter.state_dim == 9 + 9 + 1
    rec = StepRecorder(adapter, capacity=50)
    actions = np.random.default_rng(0).uniform(-1, 1, (12, 6))
    _run(env, rec, actions)
    replayed = adapter.render(rec.states(0, 12))
    # The same steps taken in an env that renders as it goes (its tracking camera first drawn
    # at the same state as the replay's, as the camera keeps its offset from the body).
    shown = make_render()
    shown.reset(seed=0)
    shown.render()
    _fast_mujoco_render(shown)
    shown.reset(seed=3)
    direct = []
    for a in actions:
        direct.append(shown.render())
        shown.step(a)
    assert replayed.shape == (12, 64, 64, 3)
    assert np.abs(replayed.astype(int) - np.stack(direct)).mean() < 1.0
    assert not np.array_equal(replayed[0], replayed[-1])  # the cheetah moved
    adapter.close()
    shown.close()


def test_sokoban_replays_its_grid():
    env = gym.make("pbrl/Sokoban-Push-5x5-1-v0", render_mode="rgb_array")
    adapter = state_adapter(env)
    assert isinstance(adapter, GridState) and adapter.dtype == np.int8
    rec = StepRecorder(adapter, capacity=10)
    env.reset(seed=1)
    direct = []
    for t, a in enumerate([1, 2, 3, 4, 1, 2]):
        rec.record(t)
        direct.append(env.render())
        env.step(a)
    assert np.array_equal(adapter.render(rec.states(0, 6)), np.stack(direct))


def test_frames_are_recorded_for_envs_without_a_restorable_state():
    env = gym.make("CartPole-v1", render_mode="rgb_array")
    env.reset(seed=0)
    adapter = state_adapter(env)
    assert isinstance(adapter, FrameState)
    rec = StepRecorder(adapter, capacity=4)
    frame = env.render()
    rec.record(0)
    out = adapter.render(rec.states(0, 1))
    assert max(out.shape[1:3]) <= 96
    k = int(np.ceil(max(frame.shape[:2]) / 96))
    assert np.array_equal(out[0], frame[::k, ::k])
    with pytest.raises(ConfigError, match="needs render_mode='rgb_array'"):
        FrameState(gym.make("CartPole-v1"))
    assert not restores_state(env) and restores_state(gym.make("pbrl/Sokoban-Push-5x5-1-v0"))
    fresh = gym.make("CartPole-v1", render_mode="rgb_array")  # not reset yet
    assert FrameState(fresh).state_dim == out[0].size


def test_recorder_refuses_overwritten_steps():
    env = gym.make("pbrl/Sokoban-Push-5x5-1-v0")
    env.reset(seed=0)
    adapter = state_adapter(env)
    rec = StepRecorder(adapter, capacity=3)
    grids = []
    for t, action in enumerate([0, 1, 2, 3, 1]):  # moves change the grid between records
        rec.record(t)
        grids.append(adapter.capture())
        env.step(action)
    assert len({g.tobytes() for g in grids}) > 1
    np.testing.assert_array_equal(rec.states(2, 3), np.stack(grids[2:]))  # the newest three
    with pytest.raises(QueryError, match=r"states\(1, 3\): steps no longer recorded"):
        rec.states(1, 3)
    with pytest.raises(ConfigError, match="capacity >= 1"):
        StepRecorder(state_adapter(env), capacity=0)
