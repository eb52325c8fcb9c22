"""Losses of STAR's conservative critic and policy regulariser (Eq. (8)-(10))."""

from __future__ import annotations

import math

import pytest
import torch

from agents.common.networks import QNet, ValueNet
from agents.conservative import (
    ConservativeCritic,
    ConservativeNets,
    STARConfig,
    conservative_q_loss,
    gumbel_value_loss,
    sac_policy_regularizer,
    soft_max_in_sample,
    td3_policy_regularizer,
)
from pbrl_gym.errors import ConfigError

Q = torch.tensor([[-1.0, 0.5, 2.0, 3.0]])


def test_soft_max_limits_and_monotone():
    assert soft_max_in_sample(Q, 1e4).item() == pytest.approx(Q.mean().item(), abs=1e-3)
    assert soft_max_in_sample(Q, 1e-3).item() == pytest.approx(3.0, abs=1e-2)
    vals = [soft_max_in_sample(Q, b).item() for b in (0.1, 1.0, 6.0, 100.0)]
    assert all(a > b for a, b in zip(vals, vals[1:], strict=False))  # beta1 > beta2 => smaller


def _fit_v(q_samples: torch.Tensor, beta: float) -> float:
    """Minimiser over a scalar V of the Gumbel loss for one state with in-sample values q.

    The loss is convex in V, so bisection on the sign of its autograd derivative finds it.
    """
    n = q_samples.numel()
    batch = {"next_obs": torch.zeros(n, 1), "next_act": torch.zeros(n, 1),
             "next_valid": torch.ones(n)}  # fmt: skip
    cfg = STARConfig(beta=beta)

    def grad(v_val: float) -> float:
        v = torch.tensor([v_val], dtype=torch.float64, requires_grad=True)
        nets = ConservativeNets(q=None, q_target=lambda o, a: q_samples.double(),  # type: ignore[arg-type]
                                v=lambda o: v.expand(n))  # fmt: skip
        loss, _ = gumbel_value_loss(batch, nets, cfg)
        loss.backward()
        return v.grad.item()

    lo, hi = q_samples.min().item() - 1.0, q_samples.max().item() + 1.0
    assert grad(lo) < 0 < grad(hi)
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if grad(mid) < 0 else (lo, mid)
    return 0.5 * (lo + hi)


@pytest.mark.parametrize("beta", [0.3, 1.0, 6.0])
def test_gumbel_regression_converges_to_soft_max(beta):
    q = Q[0]
    assert _fit_v(q, beta) == pytest.approx(soft_max_in_sample(Q, beta).item(), abs=1e-4)


def test_gumbel_regression_limits():
    q = Q[0]
    assert _fit_v(q, 200.0) == pytest.approx(q.mean().item(), abs=0.05)  # beta -> inf: mean
    assert _fit_v(q, 0.05) == pytest.approx(3.0, abs=0.1)  # beta -> 0: max


def test_gumbel_loss_masks_rows_without_next_action():
    # float64: exp(z) - z - 1 cancels for small z, so float32 sums agree only to ~1e-5
    torch.manual_seed(0)
    parts = (QNet(1, 1, (8,)), QNet(1, 1, (8,)), ValueNet(1, (8,)))
    nets = ConservativeNets(*(m.double() for m in parts))
    batch = {"next_obs": torch.randn(4, 1, dtype=torch.float64),
             "next_act": torch.randn(4, 1, dtype=torch.float64),
             "next_valid": torch.tensor([1.0, 0.0, 1.0, 0.0], dtype=torch.float64)}  # fmt: skip
    loss, _ = gumbel_value_loss(batch, nets, STARConfig())
    batch2 = {k: v[[0, 2]] for k, v in batch.items()}
    loss2, _ = gumbel_value_loss(batch2, nets, STARConfig())
    assert loss.item() == pytest.approx(loss2.item(), rel=1e-9)
    # a broken mask (the invalid rows averaged in) moves the loss by far more than that
    unmasked = dict(batch, next_valid=torch.ones(4, dtype=torch.float64))
    loss_all, _ = gumbel_value_loss(unmasked, nets, STARConfig())
    assert loss_all.item() != pytest.approx(loss2.item(), rel=1e-2)


def _const_nets(q_val: float, v_val: float) -> ConservativeNets:
    nets = ConservativeNets(QNet(2, 1, (4,)), QNet(2, 1, (4,)), ValueNet(2, (4,)))
    for net, val in ((nets.q, q_val), (nets.q_target, 0.0), (nets.v, v_val)):
        with torch.no_grad():
            for p in net.parameters():
                p.zero_()
            net.net[-1].bias.fill_(val)
    return nets


def test_conservative_q_target_eq9():
    nets = _const_nets(q_val=0.0, v_val=2.0)
    batch = {
        "obs": torch.zeros(3, 2), "act": torch.zeros(3, 1), "next_obs": torch.zeros(3, 2),
        "next_act": torch.zeros(3, 1), "reward": torch.tensor([1.0, 1.0, 1.0]),
        "terminated": torch.tensor([0.0, 1.0, 0.0]), "next_valid": torch.ones(3),
    }  # fmt: skip
    loss, _ = conservative_q_loss(batch, nets, STARConfig(), gamma=0.5)
    # targets: 1 + 0.5 * 2 = 2 (bootstrap), 1 (terminated), 2 -> mean squared error with Q = 0
    assert loss.item() == pytest.approx((4 + 1 + 4) / 3)
    sarsa = STARConfig(estimator="sarsa")  # Q_xi_target(s', a') = 0 -> targets are all 1
    batch["next_valid"] = torch.tensor([1.0, 0.0, 0.0])  # row 2 has no next action: dropped
    loss, _ = conservative_q_loss(batch, nets, sarsa, gamma=0.5)
    assert loss.item() == pytest.approx(1.0)


def test_td3_regularizer_gradient_moves_actor_towards_higher_q_xi():
    q = QNet(1, 1, (16,))
    with torch.no_grad():  # Q_xi(s, a) = -(a - 0.5)^2 approximated by a fixed quadratic
        pass
    nets = ConservativeNets(q=lambda o, a: -((a[:, 0] - 0.5) ** 2), q_target=q, v=None)  # type: ignore[arg-type]
    mean = torch.full((64, 1), -0.2, requires_grad=True)
    gen = torch.Generator().manual_seed(0)
    loss, info = td3_policy_regularizer(torch.zeros(64, 1), mean, nets, STARConfig(eta=0.1),
                                        0.1, gen)  # fmt: skip
    loss.backward()
    # descending the loss must move pi(s) from -0.2 towards Q_xi's maximiser 0.5
    assert (mean.grad < 0).all()
    assert "kl_surrogate" in info
    # eta scales the term linearly
    mean2 = mean.detach().clone().requires_grad_(True)
    loss2, _ = td3_policy_regularizer(torch.zeros(64, 1), mean2, nets, STARConfig(eta=0.2),
                                      0.1, torch.Generator().manual_seed(0))  # fmt: skip
    assert loss2.item() == pytest.approx(2 * loss.item())


def test_sac_regularizer_is_kl_up_to_log_z():
    nets = ConservativeNets(q=lambda o, a: a[:, 0] * 2.0, q_target=None, v=None)  # type: ignore[arg-type]
    action = torch.tensor([[0.5], [1.0]], requires_grad=True)
    log_prob = torch.tensor([-1.0, -2.0])
    loss, info = sac_policy_regularizer(torch.zeros(2, 1), action, log_prob, nets, STARConfig())
    assert info["kl_surrogate"] == pytest.approx(((-1 - 1) + (-2 - 2)) / 2)
    loss.backward()
    assert (action.grad < 0).all()  # pushes the sample towards higher Q_xi


def test_sac_regularizer_entropy_part_added_or_left_to_the_temperature():
    nets = ConservativeNets(q=lambda o, a: a[:, 0] * 2.0, q_target=None, v=None)  # type: ignore[arg-type]
    action = torch.tensor([[0.5], [1.0]], requires_grad=True)
    log_prob = torch.tensor([-1.0, -2.0], requires_grad=True)
    assert STARConfig().sac_entropy == "added"
    loss, _ = sac_policy_regularizer(torch.zeros(2, 1), action, log_prob, nets, STARConfig())
    assert loss.item() == pytest.approx(0.1 * ((-1 - 1) + (-2 - 2)) / 2)  # eta * mean(log pi - Q)
    loss.backward()
    assert log_prob.grad.tolist() == pytest.approx([0.05, 0.05])  # lowers log pi: more entropy

    log_prob.grad = None
    absorbed = STARConfig(sac_entropy="absorbed")
    loss, info = sac_policy_regularizer(torch.zeros(2, 1), action, log_prob, nets, absorbed)
    assert loss.item() == pytest.approx(-0.1 * (1.0 + 2.0) / 2)  # -eta * mean Q_xi
    assert info["kl_surrogate"] == pytest.approx(((-1 - 1) + (-2 - 2)) / 2)
    loss.backward()
    assert log_prob.grad is None  # no push on the entropy
    with pytest.raises(ConfigError, match="sac_entropy='both'"):
        STARConfig(sac_entropy="both")  # type: ignore[arg-type]


def test_conservative_critic_learns_soft_value_of_a_bandit():
    # One state, terminal transitions, rewards equal to the action: Q_xi(s, a) -> a.
    cc = ConservativeCritic(1, 1, STARConfig(hidden_sizes=(32,), lr=3e-3), gamma=0.9, seed=0)
    gen = torch.Generator().manual_seed(1)
    for _ in range(300):
        a = torch.rand(64, 1, generator=gen) * 2 - 1
        batch = {"obs": torch.zeros(64, 1), "act": a, "reward": a[:, 0],
                 "next_obs": torch.zeros(64, 1), "next_act": a, "next_valid": torch.ones(64),
                 "terminated": torch.ones(64)}  # fmt: skip
        cc.update(batch)
    with torch.no_grad():
        q = cc.nets.q(torch.zeros(3, 1), torch.tensor([[-0.8], [0.0], [0.8]]))
    assert q.tolist() == pytest.approx([-0.8, 0.0, 0.8], abs=0.1)
    # V_xi(s) ~ beta log E exp(a / beta) over a ~ U(-1, 1), slightly above the mean 0
    beta = 6.0
    expected = beta * math.log(beta * (math.exp(1 / beta) - math.exp(-1 / beta)) / 2)
    with torch.no_grad():
        v = cc.nets.v(torch.zeros(1, 1)).item()
    assert v == pytest.approx(expected, abs=0.1)


def test_config_errors():
    with pytest.raises(ConfigError, match="beta=0"):
        STARConfig(beta=0)
    with pytest.raises(ConfigError, match="eta=-1"):
        STARConfig(eta=-1)
    with pytest.raises(ConfigError, match="estimator='mean'"):
        STARConfig(estimator="mean")  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="needs sigma"):
        ConservativeCritic(1, 1, STARConfig(hidden_sizes=(4,)), 0.9).regularizer("td3")
