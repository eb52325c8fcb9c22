"""The losses of DQN and of STAR's regularised DQN (Eq. (12) of the STAR paper).

Every loss is a pure function ``f(batch, nets, cfg) -> (loss, info)``. A batch holds tensors

* ``obs (B, D)``, ``next_obs (B, D)``: encoded observations (one-hot for Discrete spaces),
* ``act (B,)`` int64, ``reward (B,)``, ``terminated (B,)`` float 0/1,
* optionally ``discount (B,)``: the factor of the bootstrapped value, ``gamma^k`` for a k-step
  return in ``reward`` (absent: ``cfg.gamma``, one step),
* for STAR also ``qhat (B, A)`` (the graph's conservative Q-hat of ``s``) and ``mask (B, A)``
  bool (the in-sample action set dA(s) of ``s``), and optionally ``reward_scale`` (a 0-d
  tensor): the factor ``c`` the stored rewards carry over the reward model's output (absent:
  1).

Policy regulariser (L_reg of Eq. (12)): with pi_theta = softmax over dA(s) of Q_theta(s, .) / c
and pi-hat = softmax over dA(s) of Q-hat(s, .) / (temperature * c), L_reg = KL(pi_theta ||
pi-hat), the same direction as Eq. (10) (the learned policy is pulled towards the conservative
reference and is penalised for mass where pi-hat has little; mode-seeking). Dividing by ``c``
gives both softmaxes the values in the reward model's units, as the paper's unscaled rewards
(``DiscreteAgentConfig.temperature_units``). Only Q_theta receives gradients.

Example:
    >>> import torch
    >>> nets = QNets.build(obs_dim=4, num_actions=3, hidden_sizes=(16,), seed=0)
    >>> batch = {"obs": torch.zeros(2, 4), "act": torch.tensor([0, 2]),
    ...          "reward": torch.ones(2), "next_obs": torch.zeros(2, 4),
    ...          "terminated": torch.tensor([0.0, 1.0]), "qhat": torch.zeros(2, 3),
    ...          "mask": torch.tensor([[True, False, False], [True, True, True]])}
    >>> loss, info = regularized_td_loss(batch, nets, RegularizedTDConfig(eta=0.1))
    >>> sorted(info)
    ['q_mean', 'reg_loss', 'td_loss']
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch

from agents.common.networks import QNets
from pbrl_gym.errors import ConfigError

__all__ = [
    "QNets",
    "TDConfig",
    "RegularizedTDConfig",
    "td_loss",
    "in_sample_kl",
    "regularized_td_loss",
]


@dataclass(frozen=True)
class TDConfig:
    """Settings of the one-step TD loss."""

    gamma: float = 0.99
    """Discount factor (Table 8a: 0.99)."""
    double_q: bool = field(default=False, kw_only=True)
    """Double DQN target (van Hasselt et al., 2016): the online network picks
    ``a* = argmax_a' Q_theta(s', a')`` and the target network values it, instead of
    ``max_a' Q_target(s', a')``, which the noise in the estimates biases upwards."""

    def __post_init__(self) -> None:
        if not 0.0 <= self.gamma < 1.0:
            raise ConfigError(f"TDConfig: expected 0 <= gamma < 1, got {self.gamma}.")


@dataclass(frozen=True)
class RegularizedTDConfig(TDConfig):
    """Settings of the regularised loss of Eq. (12)."""

    eta: float = 0.1
    """Weight of L_reg (Table 8b: 0.1)."""
    temperature: float = 1.0
    """Temperature of the reference policy pi-hat = softmax(Q-hat / temperature) over dA(s)."""

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.eta < 0:
            raise ConfigError(f"RegularizedTDConfig: expected eta >= 0, got {self.eta}.")
        if self.temperature <= 0:
            raise ConfigError(
                f"RegularizedTDConfig: expected temperature > 0, got {self.temperature}."
            )


def td_loss(
    batch: dict[str, torch.Tensor], nets: QNets, cfg: TDConfig
) -> tuple[torch.Tensor, dict[str, float]]:
    """DQN's squared TD error, the first term of Eq. (12).

    ``y = r + gamma * (1 - terminated) * max_a' Q_target(s', a')``, or with ``cfg.double_q``
    ``y = r + gamma * (1 - terminated) * Q_target(s', argmax_a' Q_theta(s', a'))``; terminal
    transitions do not bootstrap, truncated ones do. A batch with ``discount`` uses it in place
    of ``gamma`` (multi-step returns: ``r`` the k-step return, ``s'`` the state k steps on).

    Returns:
        Scalar loss and ``{"td_loss", "q_mean"}``.
    """
    return _td_from(nets.q(batch["obs"]), batch, nets, cfg)


def _td_from(
    q_all: torch.Tensor, batch: dict[str, torch.Tensor], nets: QNets, cfg: TDConfig
) -> tuple[torch.Tensor, dict[str, float]]:
    q = q_all.gather(1, batch["act"].long()[:, None]).squeeze(1)
    with torch.no_grad():
        next_q = nets.target(batch["next_obs"])
        if cfg.double_q:
            chosen = nets.q(batch["next_obs"]).argmax(dim=1, keepdim=True)
            next_v = next_q.gather(1, chosen).squeeze(1)
        else:
            next_v = next_q.max(dim=1).values
        discount = batch.get("discount", cfg.gamma)
        y = batch["reward"] + discount * (1.0 - batch["terminated"]) * next_v
    loss = ((q - y) ** 2).mean()
    return loss, {"td_loss": float(loss.detach()), "q_mean": float(q.detach().mean())}


def in_sample_kl(
    q_theta: torch.Tensor, q_hat: torch.Tensor, mask: torch.Tensor, temperature: float = 1.0
) -> torch.Tensor:
    """KL(pi_theta || pi-hat) of the two Boltzmann policies restricted to dA(s).

    Args:
        q_theta: ``(B, A)`` Q_theta(s, .) (gradients flow through it).
        q_hat: ``(B, A)`` conservative Q-hat(s, .) (treated as a constant).
        mask: ``(B, A)`` bool, the in-sample actions dA(s); every row needs one True entry.
        temperature: Temperature of pi-hat.

    Returns:
        ``(B,)`` non-negative divergences; 0 where ``|dA(s)| == 1``.

    Example:
        >>> q = torch.tensor([[0.0, 5.0, 9.0]])
        >>> m = torch.tensor([[True, True, False]])
        >>> float(in_sample_kl(q, q, m)) < 1e-6
        True
    """
    neg = torch.finfo(q_theta.dtype).min
    log_pi = torch.log_softmax(q_theta.masked_fill(~mask, neg), dim=1)
    log_ref = torch.log_softmax((q_hat.detach() / temperature).masked_fill(~mask, neg), dim=1)
    terms = torch.where(mask, log_pi.exp() * (log_pi - log_ref), torch.zeros_like(log_pi))
    return terms.sum(dim=1)


def regularized_td_loss(
    batch: dict[str, torch.Tensor], nets: QNets, cfg: RegularizedTDConfig
) -> tuple[torch.Tensor, dict[str, float]]:
    """Eq. (12): ``E[(Q_theta(s, a) - y)^2] + eta * E[KL(pi_theta || pi-hat)]`` over dA(s).

    The TD error uses the values as stored; the KL's softmaxes see them divided by the batch's
    ``reward_scale`` (see the module docstring).

    Returns:
        Scalar loss and ``{"td_loss", "reg_loss", "q_mean"}``.
    """
    q_all = nets.q(batch["obs"])
    td, info = _td_from(q_all, batch, nets, cfg)
    scale = batch.get("reward_scale", 1.0)
    reg = in_sample_kl(q_all / scale, batch["qhat"] / scale, batch["mask"], cfg.temperature)
    reg = reg.mean()
    info["reg_loss"] = float(reg.detach())
    return td + cfg.eta * reg, info
