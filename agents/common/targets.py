"""Target-network and TD-target helpers (pure functions).

Example:
    >>> import torch
    >>> td_target(torch.ones(2), torch.tensor([1.0, 5.0]), torch.tensor([0.0, 1.0]), 0.9)
    tensor([1.9000, 1.0000])
"""

from __future__ import annotations

import torch
from torch import nn

__all__ = ["polyak_update", "td_target", "hard_update"]


@torch.no_grad()
def polyak_update(target: nn.Module, source: nn.Module, tau: float) -> None:
    """``target <- (1 - tau) * target + tau * source``, parameter by parameter, in place."""
    for t, s in zip(target.parameters(), source.parameters(), strict=True):
        t.lerp_(s, tau)


@torch.no_grad()
def hard_update(target: nn.Module, source: nn.Module) -> None:
    """Copy ``source``'s parameters into ``target``."""
    target.load_state_dict(source.state_dict())


def td_target(
    reward: torch.Tensor,
    next_value: torch.Tensor,
    terminated: torch.Tensor,
    gamma: float | torch.Tensor,
) -> torch.Tensor:
    """One-step TD target ``r + gamma * (1 - terminated) * V(s')``.

    ``terminated`` transitions do not bootstrap (the absorbing state's value is 0); truncated
    ones do, so the caller passes only the ``terminated`` flag.

    Args:
        reward: ``(B,)``.
        next_value: ``(B,)`` value of the next state.
        terminated: ``(B,)`` 1.0 where the episode reached a terminal state.
        gamma: Discount factor, or ``(B,)`` per-transition discounts (``gamma^k`` of
            ``k``-step returns).

    Returns:
        ``(B,)`` targets (no gradient is stopped here; callers compute them under ``no_grad``).
    """
    return reward + gamma * (1.0 - terminated) * next_value
