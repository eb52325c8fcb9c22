from __future__ import annotations

import numpy as np
import pytest
import torch

from agents.common.targets import polyak_update, td_target
from agents.td3 import TD3, TD3Config, actor_loss, critic_loss
from pbrl_gym.errors import ConfigError

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _batch(n=8, obs_dim=3, act_dim=2, terminated=0.0):
    g = torch.Generator().manual_seed(0)
    return {
        "obs": torch.randn(n, obs_dim, generator=g),
        "act": torch.rand(n, act_dim, generator=g) * 2 - 1,
        "reward": torch.ones(n),
        "next_obs": torch.randn(n, obs_dim, generator=g),
        "terminated": torch.full((n,), terminated),
    }


def test_td_target_terminated_does_not_bootstrap():
    y = td_target(
        torch.tensor([1.0, 1.0]), torch.tensor([10.0, 10.0]), torch.tensor([0.0, 1.0]), 0.5
    )
    assert y.tolist() == [6.0, 1.0]


def test_critic_loss_target_is_reward_on_terminal_transitions():
    td3 = TD3(3, 2, TD3Config(hidden_sizes=(16,)), seed=0)
    b = _batch(terminated=1.0)
    _, info = critic_loss(b, td3.nets, td3.cfg, td3.generator)
    assert info["target_mean"] == pytest.approx(1.0)
    _, info = critic_loss(_batch(terminated=0.0), td3.nets, td3.cfg, td3.generator)
    assert info["target_mean"] != pytest.approx(1.0)


def test_actor_loss_gradient_ascends_q():
    td3 = TD3(3, 2, TD3Config(hidden_sizes=(16,)), seed=0)
    b = _batch()
    before = td3.nets.critic.min(b["obs"], td3.nets.actor(b["obs"])).mean().item()
    opt = torch.optim.SGD(td3.nets.actor.parameters(), lr=1e-2)
    for _ in range(20):
        loss, _ = actor_loss(b, td3.nets, td3.cfg)
        opt.zero_grad()
        loss.backward()
        opt.step()
    after = td3.nets.critic.min(b["obs"], td3.nets.actor(b["obs"])).mean().item()
    assert after > before


def test_update_learns_constant_reward_value():
    cfg = TD3Config(hidden_sizes=(32,), gamma=0.5, lr=1e-2, tau=0.1)
    td3 = TD3(3, 2, cfg, seed=0)
    for _ in range(300):
        td3.update(_batch(n=32))
    q = td3.q_value(_batch()["obs"], _batch()["act"])
    assert q.mean().item() == pytest.approx(2.0, abs=0.3)  # 1 / (1 - 0.5)


def test_polyak_update():
    a, b = torch.nn.Linear(2, 2), torch.nn.Linear(2, 2)
    w = a.weight.detach().clone()
    polyak_update(a, b, 0.25)
    torch.testing.assert_close(a.weight, 0.75 * w + 0.25 * b.weight)


def test_act_bounds_and_seed():
    a1 = TD3(3, 2, TD3Config(hidden_sizes=(8,)), seed=3).act(np.zeros(3, np.float32))
    a2 = TD3(3, 2, TD3Config(hidden_sizes=(8,)), seed=3).act(np.zeros(3, np.float32))
    assert a1.shape == (2,) and np.all(np.abs(a1) <= 1) and np.array_equal(a1, a2)


def test_state_dict_roundtrip():
    t1 = TD3(3, 2, TD3Config(hidden_sizes=(8,)), seed=0)
    t1.update(_batch())
    t1.update(_batch())
    t2 = TD3(3, 2, TD3Config(hidden_sizes=(8,)), seed=1)
    t2.load_state_dict(t1.state_dict())
    o = torch.zeros(1, 3)
    assert torch.equal(t1.policy_action(o), t2.policy_action(o)) and t2.updates == 2


def test_config_errors():
    with pytest.raises(ConfigError, match="exploration_noise=0"):
        TD3Config(exploration_noise=0)
    with pytest.raises(ConfigError, match="policy_delay=0"):
        TD3Config(policy_delay=0)
    assert TD3Config().paper_scale().hidden_sizes == (1024, 1024)


def test_preactivation_penalty_pulls_actor_out_of_saturation():
    b = _batch()
    td3 = TD3(3, 2, TD3Config(hidden_sizes=(16,), preact_penalty=1.0), seed=0)
    with torch.no_grad():
        td3.nets.actor.net[-1].bias.fill_(6.0)  # tanh(6) = 1: saturated
    _, info = actor_loss(b, td3.nets, td3.cfg)
    assert info["saturation"] == 1.0
    loss, _ = actor_loss(b, td3.nets, td3.cfg)
    loss.backward()
    assert (td3.nets.actor.net[-1].bias.grad > 0).all()  # descent lowers the pre-activation
    no_pen = TD3(3, 2, TD3Config(hidden_sizes=(16,), preact_penalty=0.0), seed=0)
    with torch.no_grad():
        no_pen.nets.actor.net[-1].bias.fill_(6.0)
    loss, _ = actor_loss(b, no_pen.nets, no_pen.cfg)
    loss.backward()
    assert no_pen.nets.actor.net[-1].bias.grad.abs().max() < 1e-3  # vanished through tanh
