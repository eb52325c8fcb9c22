from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch

from agents.offline.agent import OfflineAgent, OfflineConfig
from agents.offline.data import from_arrays, load_minari
from pbrl_gym.errors import ConfigError, SpaceError

CFG = OfflineConfig(hidden_sizes=(16,), batch_size=32)


@pytest.fixture(scope="module")
def ds(pendulum_id):
    return load_minari(pendulum_id)


@pytest.mark.parametrize("kind", ["star", "iql", "td3bc", "bc"])
def test_same_seed_same_updates_and_actions_in_bounds(ds, kind):
    a, b = (OfflineAgent(ds, kind, CFG, seed=3) for _ in range(2))
    for _ in range(3):
        ia, ib = a.update(), b.update()
    assert ia == ib
    obs = ds.observations[5]
    act = a.predict(obs)
    np.testing.assert_array_equal(act, b.predict(obs))
    assert act.shape == (1,) and -2.0 <= act[0] <= 2.0 and act.dtype == np.float32


def test_star_trains_its_conservative_critic_on_next_pairs(ds):
    agent = OfflineAgent(ds, "star", CFG, seed=0)
    before = [p.detach().clone() for p in agent.xi.q.parameters()]
    info = agent.update()
    assert {"xi/q_xi_loss", "xi/v_loss", "awr_weight", "q_loss", "v_loss"} <= set(info)
    assert any(not torch.equal(p, q) for p, q in zip(before, agent.xi.q.parameters(), strict=True))
    assert OfflineAgent(ds, "iql", CFG).xi is None


def test_saved_policy_acts_like_the_agent(ds, tmp_path):
    agent = OfflineAgent(ds, "star", CFG, seed=0)
    for _ in range(5):
        agent.update()
    agent.save(tmp_path / "c.pt")
    back = OfflineAgent.load_policy(tmp_path / "c.pt")
    for i in (0, 100, 700):
        np.testing.assert_allclose(
            back.predict(ds.observations[i]), agent.predict(ds.observations[i])
        )
    import agents
    from agents.registry import CheckpointError

    with pytest.raises(CheckpointError, match=r"the checkpoint of an offline agent \(offline-star"
                                              r".*OfflineAgent.load_policy\(path\)"):  # fmt: skip
        agents.load(tmp_path / "c.pt")  # as pbrl-gym collect would


def test_unknown_kind_and_unbounded_actions_are_refused(ds):
    with pytest.raises(ConfigError, match=r"kind='cql': expected one of \('star', 'iql'"):
        OfflineAgent(ds, "cql", CFG)
    free = from_arrays(np.zeros((4, 3)), np.zeros((4, 1)), np.zeros(4), np.zeros(4), np.zeros(4),
                       action_space=gym.spaces.Box(-np.inf, np.inf, (1,)))  # fmt: skip
    with pytest.raises(SpaceError, match="needs a bounded Box action space"):
        OfflineAgent(free, "iql", CFG)


def test_config_validation_and_round_trip():
    with pytest.raises(ConfigError, match=r"expectile=1.0: expected in \(0, 1\)"):
        OfflineConfig(expectile=1.0)
    cfg = OfflineConfig(hidden_sizes=(8, 8))
    assert OfflineConfig.from_dict(cfg.to_dict()) == cfg
