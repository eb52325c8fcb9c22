"""Paired comparison of two methods over the seeds both ran: mean difference, how many seeds the
first is ahead on, the standard error, and the exact one-sided sign-flip (permutation) p value.

The sign-flip test asks how often a lead as large as the observed one would appear if the sign
of each seed's difference were a fair coin (the null of exchangeable methods within a seed). Its
p value is the share of the ``2**n`` sign patterns of ``|d|`` whose sum reaches the observed sum.
The count is exact for up to ``EXACT_MAX`` seeds: a meet-in-the-middle split enumerates
``2**(n/2)`` subset sums per half and counts the pairs of sums that reach the bar with a sorted
search, so 42 seeds take about a second rather than ``2**42`` sums.

Example:
    >>> sign_flip_p([3.0, 1.0, -1.0, 2.0])  # 3 of the 16 patterns reach the observed sum, 5
    0.1875
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

__all__ = ["EXACT_MAX", "paired_summary", "sign_flip_p"]

EXACT_MAX = 48
"""Largest seed count whose sign-flip p is counted exactly (two halves of ``2**24`` sums)."""


def _subset_sums(x: np.ndarray) -> np.ndarray:
    """All ``2**len(x)`` sums of ``+-x_i``."""
    sums = np.zeros(1)
    for v in x:
        sums = np.concatenate([sums + v, sums - v])
    return sums


def sign_flip_p(diffs: Sequence[float]) -> float:
    """Exact one-sided p value of the sign-flip test that the mean of ``diffs`` is above 0.

    Args:
        diffs: (n,) per-seed differences A - B, ``1 <= n <= EXACT_MAX``.

    Returns:
        The share of the ``2**n`` sign patterns ``s`` with ``sum(s * |diffs|) >= sum(diffs)``
        (ties count as reaching it, so the p value is never too small).
    """
    d = np.asarray(diffs, dtype=np.float64)
    if d.ndim != 1 or not 1 <= d.size <= EXACT_MAX:
        raise ValueError(
            f"sign_flip_p expects a 1-d sequence of 1 to {EXACT_MAX} differences, got shape "
            f"{d.shape}"
        )
    if not np.isfinite(d).all():
        raise ValueError(f"sign_flip_p expects finite differences, got {d.tolist()}")
    mag = np.abs(d)
    # float sums of the same pattern in another order may differ in the last bits
    bar = d.sum() - 1e-9 * max(mag.sum(), 1.0)
    half = d.size // 2
    left, right = _subset_sums(mag[:half]), np.sort(_subset_sums(mag[half:]))
    reach = right.size - np.searchsorted(right, bar - left, side="left")
    return float(reach.sum() / 2.0**d.size)


def paired_summary(
    a: dict[int, float | None], b: dict[int, float | None]
) -> dict[str, float | int | list]:
    """Paired statistics of ``a - b`` over the seeds both hold a figure for.

    Args:
        a, b: per seed, one method's figure (``None`` where the seed has none).

    Returns:
        ``seeds`` and ``diff`` (per common seed), ``mean``, ``ahead`` (seeds with ``a > b``),
        ``n``, ``sd`` and ``se`` of the differences (``nan`` below 2 seeds) and ``p`` (one-sided
        sign-flip p that ``a`` leads; ``nan`` without seeds or past ``EXACT_MAX``).
    """
    seeds = sorted(s for s in set(a) & set(b) if a[s] is not None and b[s] is not None)
    d = np.array([a[s] - b[s] for s in seeds], dtype=np.float64)
    n = len(d)
    sd = float(d.std(ddof=1)) if n > 1 else float("nan")
    return {
        "seeds": seeds,
        "diff": d.tolist(),
        "n": n,
        "mean": float(d.mean()) if n else float("nan"),
        "ahead": int((d > 0).sum()),
        "sd": sd,
        "se": sd / np.sqrt(n) if n > 1 else float("nan"),
        "p": sign_flip_p(d) if 1 <= n <= EXACT_MAX else float("nan"),
    }
