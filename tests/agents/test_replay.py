from __future__ import annotations

import numpy as np
import pytest

from agents.common.replay import ReplayBuffer
from pbrl_gym.errors import ConfigError


def _fill(buf: ReplayBuffer, episodes: list[tuple[int, bool]]) -> list[tuple[int, int, bool]]:
    """Add episodes of given (length, terminated); obs = global step id, act = step id too."""
    rows, t = [], 0
    for length, terminated in episodes:
        for k in range(length):
            last = k == length - 1
            buf.add(
                np.full(2, t, np.float32), np.full(1, t, np.float32), float(t),
                np.full(2, t + 1, np.float32),
                terminated=last and terminated, truncated=last and not terminated,
            )  # fmt: skip
            rows.append((t, k, last))
            t += 1
    return rows


def test_next_action_aligned_across_episode_ends():
    buf = ReplayBuffer(obs_dim=2, act_dim=1, capacity=100)
    rows = _fill(buf, [(3, True), (4, False), (2, True)])
    for i, (t, _, last) in enumerate(rows):
        assert buf.obs[i, 0] == t and buf.next_obs[i, 0] == t + 1
        if last:
            assert not buf.next_valid[i]
        else:
            assert buf.next_valid[i]
            assert buf.next_act[i, 0] == t + 1  # the action taken at s' = obs of step t+1
            assert buf.obs[i + 1, 0] == buf.next_obs[i, 0]
    assert buf.terminated.tolist()[:9] == [0, 0, 1, 0, 0, 0, 0, 0, 1]
    assert buf.truncated.tolist()[:9] == [0, 0, 0, 0, 0, 0, 1, 0, 0]


def test_wraparound_keeps_links():
    buf = ReplayBuffer(obs_dim=2, act_dim=1, capacity=5)
    _fill(buf, [(7, False)])  # indices 0..4 then 5,6 overwrite 0,1
    assert len(buf) == 5 and buf.pos == 2
    # slot 0 holds step 5, whose next action (step 6) sits in slot 1
    assert buf.obs[0, 0] == 5 and buf.next_valid[0] and buf.next_act[0, 0] == 6
    assert buf.obs[4, 0] == 4 and buf.next_act[4, 0] == 5
    assert not buf.next_valid[1]  # step 6 ended the episode (truncated)


def test_end_episode_cuts_link():
    buf = ReplayBuffer(2, 1, 10)
    buf.add(np.zeros(2), [0.0], 0.0, np.ones(2), terminated=False, truncated=False)
    buf.end_episode()
    buf.add(np.ones(2), [1.0], 0.0, np.ones(2), terminated=False, truncated=False)
    assert not buf.next_valid[0]


def test_sample_shapes_and_seed():
    buf = ReplayBuffer(3, 2, 50)
    for i in range(20):
        buf.add(np.full(3, i), np.zeros(2), i, np.full(3, i + 1), terminated=False,
                truncated=i == 19)  # fmt: skip
    b1 = buf.sample(8, np.random.default_rng(0))
    b2 = buf.sample(8, np.random.default_rng(0))
    assert b1["obs"].shape == (8, 3) and b1["act"].shape == (8, 2) and b1["reward"].shape == (8,)
    assert (b1["idx"] == b2["idx"]).all()
    assert (b1["reward"] == b1["obs"][:, 0]).all()


def test_relabel_changes_stored_rewards():
    buf = ReplayBuffer(2, 1, 10)
    _fill(buf, [(6, True)])
    before = buf.reward[:6].copy()
    buf.relabel(lambda o, a: o[:, 0] * 10.0 + a[:, 0], chunk=4)
    assert not np.allclose(before, buf.reward[:6])
    np.testing.assert_allclose(buf.reward[:6], np.arange(6) * 11.0)
    with pytest.raises(ConfigError, match="expected \\(4,\\)"):
        buf.relabel(lambda o, a: np.zeros(1), chunk=4)


def test_state_dict_roundtrip():
    buf = ReplayBuffer(2, 1, 10)
    _fill(buf, [(4, False)])
    other = ReplayBuffer(2, 1, 10)
    other.load_state_dict(buf.state_dict())
    assert other.size == 4 and np.array_equal(other.next_act, buf.next_act)
    other.add(np.zeros(2), [9.0], 0.0, np.ones(2), terminated=False, truncated=False)
    with pytest.raises(ConfigError, match="capacity"):
        ReplayBuffer(2, 1, 11).load_state_dict(buf.state_dict())


def test_bad_capacity():
    with pytest.raises(ConfigError, match="capacity=0"):
        ReplayBuffer(2, 1, 0)
