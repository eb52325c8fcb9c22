from __future__ import annotations

import pytest
import torch

from agents.common.entropy import RunningMeanStd, StateEntropyReward, knn_distance


def test_knn_distance_exact_on_a_line():
    particles = torch.arange(10.0).reshape(-1, 1)
    d = knn_distance(torch.tensor([[0.0], [4.5]]), particles, k=3, chunk=4)
    # 0: neighbours at 0, 1, 2 -> 2; 4.5: 4, 5 (0.5), 3, 6 (1.5) -> 1.5
    assert d.tolist() == [2.0, 1.5]


def test_the_reward_skips_the_state_itself_as_pebbles_kthvalue_k_plus_1():
    particles = torch.arange(10.0).reshape(-1, 1)
    reward = StateEntropyReward(k=2)
    r = reward(particles[[0, 5]], particles)
    # 0: other neighbours 1, 2 -> 2; 5: 4 and 6 at 1, 3 and 7 at 2 -> the 2nd other is at 1
    assert (r * reward.rms.std).tolist() == pytest.approx([2.0, 1.0])


def test_sparse_states_get_higher_reward():
    g = torch.Generator().manual_seed(0)
    particles = torch.randn(500, 2, generator=g) * 0.1
    reward = StateEntropyReward(k=5)
    r = reward(torch.tensor([[0.0, 0.0], [3.0, 3.0]]), particles)
    assert r[1] > 10 * r[0]


def test_running_std():
    rms = RunningMeanStd()
    x = torch.arange(100.0)
    rms.update(x[:50])
    rms.update(x[50:])
    assert rms.mean == pytest.approx(49.5, rel=1e-3)
    assert rms.std == pytest.approx(x.std(unbiased=False).item(), rel=1e-3)
