"""Query samplers: which candidate pairs are worth a label.

Each sampler is a pure function ``score(probs) -> (N,)`` over the ensemble's predicted preference
probabilities ``probs: (M, N)`` of ``N`` candidate pairs; the highest-scoring ``n`` are queried.
``"uniform"`` draws ``n`` candidates at random; the uncertainty-based samplers (PEBBLE, Lee et
al., 2021) draw ``candidate_factor * n`` candidates (10 by default) and keep the top ``n``.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from pbrl_gym.errors import ConfigError

__all__ = ["SAMPLERS", "disagreement_score", "entropy_score", "check_sampler"]


def disagreement_score(probs: np.ndarray) -> np.ndarray:
    """Ensemble standard deviation of ``P[sigma1 > sigma0]``: ``(M, N) -> (N,)``."""
    return probs.std(axis=0)


def entropy_score(probs: np.ndarray) -> np.ndarray:
    """Mean over members of the binary entropy of each member's preference: ``(M, N) -> (N,)``."""
    p = np.clip(probs, 1e-7, 1 - 1e-7)
    return (-(p * np.log(p) + (1 - p) * np.log(1 - p))).mean(axis=0)


SAMPLERS: dict[str, Callable[[np.ndarray], np.ndarray] | None] = {
    "uniform": None,
    "disagreement": disagreement_score,
    "entropy": entropy_score,
}


def check_sampler(name: str) -> str:
    """Return ``name`` if it is a known sampler, else raise :class:`ConfigError`."""
    if name not in SAMPLERS:
        raise ConfigError(f"sampler must be one of {sorted(SAMPLERS)}; got {name!r}")
    return name
