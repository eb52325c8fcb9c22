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


class _AllIndices:
    """An rng stand-in whose ``integers`` returns every index in order."""

    def integers(self, low, high, size):
        return np.arange(low, high)[:size]


def test_n_step_returns_stop_at_episode_ends():
    buf = ReplayBuffer(obs_dim=2, act_dim=1, capacity=100)
    rows = _fill(buf, [(3, True), (4, False), (2, True)])  # reward of step t is t
    g = 0.5
    b = buf.sample(len(rows), _AllIndices(), n_step=3, gamma=g)
    # episode 1 (steps 0-2, terminated), episode 2 (3-6, truncated), episode 3 (7-8, terminated)
    want = {
        0: (0 + g * 1 + g * g * 2, 3, 1.0, g**3), 1: (1 + g * 2, 3, 1.0, g**2), 2: (2, 3, 1.0, g),
        3: (3 + g * 4 + g * g * 5, 6, 0.0, g**3), 4: (4 + g * 5 + g * g * 6, 7, 0.0, g**3),
        5: (5 + g * 6, 7, 0.0, g**2), 6: (6, 7, 0.0, g), 7: (7 + g * 8, 9, 1.0, g**2),
        8: (8, 9, 1.0, g),
    }  # fmt: skip
    for i, (ret, next_obs, term, disc) in want.items():
        assert b["reward"][i].item() == pytest.approx(ret), i
        assert b["next_obs"][i, 0].item() == next_obs, i
        assert b["terminated"][i].item() == term, i
        assert b["discount"][i].item() == pytest.approx(disc), i
    # next_act / next_valid stay one-step (for the in-distribution critic)
    assert b["next_act"][3, 0].item() == 4 and b["next_valid"][6].item() == 0
    one = buf.sample(len(rows), _AllIndices())
    assert "discount" not in one and one["reward"].tolist() == [float(t) for t, _, _ in rows]
    with pytest.raises(ConfigError, match="expected n_step >= 1, got 0"):
        buf.sample(2, np.random.default_rng(0), n_step=0)


def test_n_step_returns_follow_links_across_the_wrap_and_stop_at_the_newest():
    buf = ReplayBuffer(obs_dim=2, act_dim=1, capacity=5)
    for t in range(7):  # one open episode; slots 0,1 hold steps 5,6, slot 4 holds step 4
        buf.add(np.full(2, t), [t], float(t), np.full(2, t + 1), terminated=False,
                truncated=False)  # fmt: skip
    reward, last, disc = buf.n_step_returns(np.array([4, 0, 1]), 3, 1.0)
    assert reward.tolist() == [4 + 5 + 6, 5 + 6, 6]  # step 6 is the newest: no successor yet
    assert last.tolist() == [1, 1, 1] and disc.tolist() == [1.0, 1.0, 1.0]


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
    # The loaded buffer goes on exactly as the original: the next transition lands in the same
    # slot and links to the open episode's last step the same way.
    for b in (buf, other):
        b.add(np.zeros(2), [9.0], 0.0, np.ones(2), terminated=False, truncated=False)
    assert other.size == buf.size == 5 and other.pos == buf.pos == 5
    fields = ("obs", "act", "reward", "true_reward", "next_obs", "next_act", "next_valid",
              "terminated", "truncated")  # fmt: skip
    for name in fields:
        np.testing.assert_array_equal(getattr(other, name), getattr(buf, name), err_msg=name)
    with pytest.raises(ConfigError, match="capacity"):
        ReplayBuffer(2, 1, 11).load_state_dict(buf.state_dict())


def test_bad_capacity():
    with pytest.raises(ConfigError, match="capacity=0"):
        ReplayBuffer(2, 1, 0)
