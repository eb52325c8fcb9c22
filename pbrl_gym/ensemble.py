"""``M`` reward MLPs held as stacked weight tensors and evaluated in one batched pass.

The member dimension leads every weight tensor, so one forward or backward pass serves the whole
ensemble (:func:`pbrl_gym.onednn.baddbmm`: ``torch.baddbmm``, with large CPU products on oneDNN),
never a Python loop over members. :class:`~pbrl_gym.reward_model.RewardModel` trains it;
:class:`~pbrl_gym.inference.EnsembleInference` evaluates a NumPy copy of its weights.

Example:
    >>> import torch
    >>> net = EnsembleMLP(6, (16, 16), members=3, generator=torch.Generator().manual_seed(0))
    >>> net(torch.zeros(5, 6)).shape
    torch.Size([3, 5])
"""

from __future__ import annotations

import math
import os

import torch
from torch import nn

from pbrl_gym.onednn import baddbmm

__all__ = ["EnsembleMLP"]


def _one_torch_thread_after_fork() -> None:
    # A process forked after torch started its intra-op thread pool (Gymnasium's async vector
    # envs fork their workers) deadlocks in its first parallel torch op unless it runs on one
    # thread: the pool's threads do not exist in the child.
    torch.set_num_threads(1)


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_one_torch_thread_after_fork)


class EnsembleMLP(nn.Module):
    """``M`` MLPs evaluated in one batched pass.

    Args:
        in_dim: Input features per step.
        hidden_sizes: Hidden widths.
        members: Ensemble size ``M``.
        generator: Seeded generator for the initial weights.
    """

    def __init__(
        self, in_dim: int, hidden_sizes: tuple[int, ...], members: int, generator: torch.Generator
    ) -> None:
        super().__init__()
        sizes = (in_dim, *hidden_sizes, 1)
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        for fan_in, fan_out in zip(sizes[:-1], sizes[1:], strict=True):
            bound = 1.0 / math.sqrt(fan_in)
            w = (torch.rand(members, fan_in, fan_out, generator=generator) * 2 - 1) * bound
            b = (torch.rand(members, 1, fan_out, generator=generator) * 2 - 1) * bound
            self.weights.append(nn.Parameter(w))
            self.biases.append(nn.Parameter(b))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``x: (M, N, in_dim)`` (or ``(N, in_dim)``, shared by all members) -> ``(M, N)``."""
        if x.dim() == 2:
            x = x.unsqueeze(0).expand(len(self.weights[0]), -1, -1)
        h = x
        last = len(self.weights) - 1
        for i, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            h = baddbmm(b, h, w)
            h = torch.tanh(h) if i == last else nn.functional.leaky_relu(h)
        return h.squeeze(-1)
