"""PEBBLE's unsupervised pre-training reward: particle-based state entropy.

The intrinsic reward of a state is the distance to its k-th nearest other state in the replay
buffer (a particle estimate of the state entropy, Liu & Abbeel 2021), divided by
a running standard deviation of those distances, as in PEBBLE (Lee et al. 2021, Sec. 4.1).

Example:
    >>> import torch
    >>> states = torch.randn(100, 3, generator=torch.Generator().manual_seed(0))
    >>> knn_distance(states[:4], states, k=5).shape
    torch.Size([4])
"""

from __future__ import annotations

from typing import Any

import torch

__all__ = ["knn_distance", "RunningMeanStd", "StateEntropyReward"]


def knn_distance(
    x: torch.Tensor, particles: torch.Tensor, k: int = 5, chunk: int = 4096
) -> torch.Tensor:
    """Euclidean distance from each row of ``x`` to its k-th nearest row of ``particles``.

    A row of ``x`` that is also a particle counts itself at distance 0, so ``k=5`` is then its
    4th other neighbour (:class:`StateEntropyReward` asks for rank ``k + 1``, as PEBBLE does).

    Args:
        x: ``(B, D)`` query states.
        particles: ``(N, D)`` reference states, ``N >= k``.
        k: Neighbour rank.
        chunk: Particles per distance block (bounds memory to ``B * chunk``).

    Returns:
        ``(B,)`` distances.
    """
    best = None
    for start in range(0, particles.shape[0], chunk):
        d = torch.cdist(x, particles[start : start + chunk])
        cand = d if best is None else torch.cat([best, d], dim=1)
        kk = min(k, cand.shape[1])
        best = cand.topk(kk, dim=1, largest=False).values
    assert best is not None
    return best[:, min(k, best.shape[1]) - 1]


class RunningMeanStd:
    """Running mean and variance (parallel-update formula of Chan et al.)."""

    def __init__(self) -> None:
        self.mean, self.var, self.count = 0.0, 1.0, 1e-4

    def update(self, x: torch.Tensor) -> None:
        """Fold a batch ``x: (B,)`` into the statistics."""
        b_mean, b_var, b = float(x.mean()), float(x.var(unbiased=False)), x.numel()
        delta, tot = b_mean - self.mean, self.count + b
        self.mean += delta * b / tot
        m2 = self.var * self.count + b_var * b + delta**2 * self.count * b / tot
        self.var, self.count = m2 / tot, tot

    @property
    def std(self) -> float:
        return max(self.var, 1e-8) ** 0.5

    def state_dict(self) -> dict[str, float]:
        return {"mean": self.mean, "var": self.var, "count": self.count}

    def load_state_dict(self, d: dict[str, Any]) -> None:
        self.mean, self.var, self.count = float(d["mean"]), float(d["var"]), float(d["count"])


class StateEntropyReward:
    """kNN state-entropy reward normalised by a running std (PEBBLE's pre-training reward).

    The states are rows of the particles (a replay batch's observations against the buffer's),
    so each one's nearest particle is itself at distance 0; the reward is the distance to the
    ``k``-th *other* neighbour, rank ``k + 1`` (PEBBLE's ``torch.kthvalue(dists, k + 1)`` in
    ``compute_state_entropy``).

    Args:
        k: Neighbour rank among the other particles (PEBBLE uses 5).
    """

    def __init__(self, k: int = 5) -> None:
        self.k = k
        self.rms = RunningMeanStd()

    def __call__(self, states: torch.Tensor, particles: torch.Tensor) -> torch.Tensor:
        """Intrinsic rewards ``(B,)`` for ``states: (B, D)`` (rows of ``particles: (N, D)``)."""
        with torch.no_grad():
            dist = knn_distance(states, particles, self.k + 1)
            self.rms.update(dist)
            return dist / self.rms.std
