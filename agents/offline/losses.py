"""Losses of the offline agents as pure functions ``f(batch, nets, cfg) -> (loss, info)``.

* IQL (Kostrikov et al. 2022): :func:`iql_value_loss` (expectile regression of ``V(s)`` on
  ``min_j Q_j(s, a)`` of dataset actions), :func:`iql_q_loss` (``Q(s, a) -> r + gamma V(s')``).
* Offline STAR (Algorithm 2 of the STAR paper): ``Q_xi`` by Eq. (9) with the in-sample soft
  maximum, fitted with :func:`agents.conservative.gumbel_value_loss` and
  :func:`agents.conservative.conservative_q_loss` on the dataset's ``(s, a, s', a')``; the policy
  regularised toward ``pi_hat ∝ exp(Q_xi)`` and extracted by advantage-weighted regression,
  :func:`star_advantage` + :func:`awr_actor_loss`. Maximising
  ``E_pi[A_theta] + eta E_pi[Q_xi]`` (Eq. (10) with its entropy part left to the behaviour
  constraint, the online ``sac_entropy="absorbed"`` reading) under ``KL(pi || pi_D) <= delta``
  gives ``pi* ∝ pi_D exp((A_theta + eta A_xi) / temperature)`` with
  ``A_xi = Q_xi(s, a) - V_xi(s)`` (subtracting the state-only ``V_xi`` changes nothing but the
  scale), so only dataset actions are ever evaluated.
* TD3+BC (Fujimoto & Gu 2021): :func:`td3bc_critic_loss`, :func:`td3bc_actor_loss`.

Example:
    >>> import torch
    >>> loss = expectile_loss(torch.tensor([1.0, -1.0]), 0.9)
    >>> round(loss.item(), 2)  # 0.9 * 1 and 0.1 * 1, averaged
    0.5
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from agents.common.networks import DeterministicActor, TwinQ, ValueNet
from agents.common.targets import td_target
from agents.offline.networks import GaussianActor

__all__ = [
    "IQLNets",
    "expectile_loss",
    "iql_value_loss",
    "iql_q_loss",
    "iql_advantage",
    "star_advantage",
    "awr_weights",
    "awr_actor_loss",
    "td3bc_critic_loss",
    "td3bc_actor_loss",
]


@dataclass
class IQLNets:
    """IQL's twin critic ``Q_theta``, its target copy and value ``V_theta``."""

    q: TwinQ
    q_target: TwinQ
    v: ValueNet


def expectile_loss(diff: torch.Tensor, expectile: float) -> torch.Tensor:
    """``mean |expectile - 1(diff < 0)| diff^2``: minimised by the ``expectile`` of the targets.

    Args:
        diff: ``(B,)`` target minus prediction.
        expectile: ``tau`` in ``(0, 1)``; 0.5 is the mean, -> 1 the maximum.
    """
    weight = torch.where(diff < 0, 1.0 - expectile, expectile)
    return (weight * diff.pow(2)).mean()


def iql_value_loss(
    batch: dict[str, torch.Tensor], nets: IQLNets, expectile: float
) -> tuple[torch.Tensor, dict[str, float]]:
    """Expectile regression of ``V(s)`` on ``min_j Q_target_j(s, a)`` (in-sample ``a``).

    Args:
        batch: ``obs (B, obs_dim)``, ``act (B, act_dim)`` (normalised actions).
        nets: IQL networks.
        expectile: ``tau``.
    """
    with torch.no_grad():
        q = nets.q_target.min(batch["obs"], batch["act"])
    v = nets.v(batch["obs"])
    loss = expectile_loss(q - v, expectile)
    return loss, {"v_loss": loss.item(), "v_mean": v.mean().item()}


def iql_q_loss(
    batch: dict[str, torch.Tensor], nets: IQLNets, gamma: float
) -> tuple[torch.Tensor, dict[str, float]]:
    """``sum_j (Q_j(s, a) - r - gamma (1 - terminated) V(s'))^2`` (no out-of-sample action).

    Args:
        batch: ``obs``, ``act``, ``reward (B,)``, ``next_obs``, ``terminated (B,)``.
        nets: IQL networks.
        gamma: Discount.
    """
    with torch.no_grad():
        y = td_target(batch["reward"], nets.v(batch["next_obs"]), batch["terminated"], gamma)
    q = nets.q(batch["obs"], batch["act"])  # (2, B)
    loss = (q - y).pow(2).mean(dim=1).sum()
    return loss, {"q_loss": loss.item(), "q_mean": q.mean().item()}


@torch.no_grad()
def iql_advantage(batch: dict[str, torch.Tensor], nets: IQLNets) -> torch.Tensor:
    """``A_theta(s, a) = min_j Q_target_j(s, a) - V(s)`` of dataset pairs, ``(B,)``."""
    return nets.q_target.min(batch["obs"], batch["act"]) - nets.v(batch["obs"])


@torch.no_grad()
def star_advantage(
    advantage: torch.Tensor, q_xi: torch.Tensor, v_xi: torch.Tensor, eta: float
) -> torch.Tensor:
    """``A_theta + eta (Q_xi(s, a) - V_xi(s))``: the advantage of the KL-regularised objective.

    Args:
        advantage: ``(B,)`` ``A_theta(s, a)``.
        q_xi: ``(B,)`` ``Q_xi(s, a)`` of the same dataset pairs.
        v_xi: ``(B,)`` the in-sample soft maximum ``V_xi(s) ≈ T^beta Q_xi(s)``.
        eta: Weight of the KL regulariser (Eq. (10)); 0 gives IQL's advantage.
    """
    return advantage + eta * (q_xi - v_xi)


def awr_weights(advantage: torch.Tensor, temperature: float, max_weight: float) -> torch.Tensor:
    """``min(exp(temperature * A), max_weight)``, ``(B,)`` (no gradient)."""
    return torch.exp(temperature * advantage.detach()).clamp(max=max_weight)


def awr_actor_loss(
    batch: dict[str, torch.Tensor], actor: GaussianActor, weights: torch.Tensor
) -> tuple[torch.Tensor, dict[str, float]]:
    """Advantage-weighted regression ``-mean w(s, a) log pi(a | s)`` on dataset pairs.

    Args:
        batch: ``obs (B, obs_dim)``, ``act (B, act_dim)`` in ``[-1, 1]``.
        actor: The Gaussian policy.
        weights: ``(B,)`` from :func:`awr_weights` (all ones: behaviour cloning).
    """
    log_prob = actor.log_prob(batch["obs"], batch["act"])
    loss = -(weights * log_prob).mean()
    return loss, {"actor_loss": loss.item(), "awr_weight": weights.mean().item()}


def td3bc_critic_loss(
    batch: dict[str, torch.Tensor],
    q: TwinQ,
    q_target: TwinQ,
    actor_target: DeterministicActor,
    gamma: float,
    policy_noise: float,
    noise_clip: float,
    generator: torch.Generator,
) -> tuple[torch.Tensor, dict[str, float]]:
    """TD3's clipped double-Q loss with target policy smoothing (Eq. (4) of the STAR paper)."""
    with torch.no_grad():
        a_next = actor_target(batch["next_obs"])
        noise = torch.randn(a_next.shape, generator=generator).to(a_next.device)
        a_next = (a_next + (policy_noise * noise).clamp(-noise_clip, noise_clip)).clamp(-1, 1)
        y = td_target(
            batch["reward"], q_target.min(batch["next_obs"], a_next), batch["terminated"], gamma
        )
    qs = q(batch["obs"], batch["act"])
    loss = (qs - y).pow(2).mean(dim=1).sum()
    return loss, {"q_loss": loss.item(), "q_mean": qs.mean().item()}


def td3bc_actor_loss(
    batch: dict[str, torch.Tensor], q: TwinQ, actor: DeterministicActor, alpha: float
) -> tuple[torch.Tensor, dict[str, float]]:
    """``-lambda mean Q_1(s, pi(s)) + mean (pi(s) - a)^2``, ``lambda = alpha / mean |Q|``."""
    pi = actor(batch["obs"])
    qv = q.q1(batch["obs"], pi)
    lam = alpha / qv.abs().mean().detach().clamp_min(1e-6)
    bc = (pi - batch["act"]).pow(2).mean()
    loss = -lam * qv.mean() + bc
    return loss, {"actor_loss": loss.item(), "bc_mse": bc.item()}
