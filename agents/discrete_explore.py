"""PEBBLE's unsupervised pre-training reward for the discrete agents: particle state entropy.

The intrinsic reward of a state is its distance to the k-th nearest of a set of stored states
(a particle estimate of the state entropy, Liu & Abbeel 2021), divided by a running standard
deviation of those distances, as in PEBBLE (Lee et al. 2021, Sec. 4.1).

Example:
    >>> import torch
    >>> reward = StateEntropyReward(k=3)
    >>> particles = torch.randn(50, 4, generator=torch.Generator().manual_seed(0))
    >>> reward(particles[:8], particles).shape
    torch.Size([8])
"""

from __future__ import annotations

from typing import Any

import torch

__all__ = ["knn_distance", "StateEntropyReward"]


def knn_distance(x: torch.Tensor, particles: torch.Tensor, k: int) -> torch.Tensor:
    """Euclidean distance from each row of ``x`` to its k-th nearest row of ``particles``.

    Args:
        x: ``(B, D)`` query states.
        particles: ``(N, D)`` reference states; a query that is also a particle counts itself.
        k: Neighbour rank (clipped to ``N``).

    Returns:
        ``(B,)`` distances.
    """
    kk = min(k, particles.shape[0])
    return torch.cdist(x, particles).topk(kk, dim=1, largest=False).values[:, kk - 1]


class StateEntropyReward:
    """kNN state-entropy reward normalised by a running standard deviation.

    Args:
        k: Neighbour rank (PEBBLE uses 5).
    """

    def __init__(self, k: int = 5) -> None:
        self.k = k
        self.mean, self.var, self.count = 0.0, 1.0, 1e-4

    def __call__(self, next_obs: torch.Tensor, particles: torch.Tensor) -> torch.Tensor:
        """Intrinsic rewards ``(B,)`` for ``next_obs: (B, D)`` against ``particles: (N, D)``."""
        with torch.no_grad():
            dist = knn_distance(next_obs, particles, self.k)
            b_mean, b_var, b = float(dist.mean()), float(dist.var(unbiased=False)), dist.numel()
            delta, total = b_mean - self.mean, self.count + b
            self.mean += delta * b / total
            m2 = self.var * self.count + b_var * b + delta**2 * self.count * b / total
            self.var, self.count = m2 / total, total
            return dist / max(self.var**0.5, 1e-8)

    def state_dict(self) -> dict[str, float]:
        """Running statistics, for checkpoints."""
        return {"mean": self.mean, "var": self.var, "count": self.count}

    def load_state_dict(self, d: dict[str, Any]) -> None:
        """Restore :meth:`state_dict`."""
        self.mean, self.var, self.count = float(d["mean"]), float(d["var"]), float(d["count"])
