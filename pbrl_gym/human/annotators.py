"""Per-annotator counts and agreement on pairs labelled by more than one person.

Pure functions over answer rows (``dict`` with ``key``, ``annotator``, ``choice``), as
:meth:`pbrl_gym.human.queue.LabelQueue.answers` returns them.

Example:
    >>> rows = [{"key": "a", "annotator": "ana", "choice": "left"},
    ...         {"key": "a", "annotator": "bo", "choice": "left"},
    ...         {"key": "b", "annotator": "ana", "choice": "right"},
    ...         {"key": "b", "annotator": "bo", "choice": "equal"}]
    >>> counts_by_annotator(rows)
    {'ana': 2, 'bo': 2}
    >>> agreement(rows)
    {'pairs': 2, 'agree': 1, 'rate': 0.5}
"""

from __future__ import annotations

from collections import Counter, defaultdict
from collections.abc import Iterable, Mapping
from typing import Any

__all__ = ["counts_by_annotator", "agreement", "agreement_text"]


def counts_by_annotator(rows: Iterable[Mapping[str, Any]]) -> dict[str, int]:
    """Answers per annotator (skips included), sorted by name."""
    counts = Counter(r["annotator"] for r in rows)
    return dict(sorted(counts.items()))


def agreement(rows: Iterable[Mapping[str, Any]]) -> dict[str, float | int]:
    """How often annotators of the same pair gave the same answer.

    Only pairs answered by at least two annotators, neither of whom skipped, count. A pair
    agrees when all its non-skipped answers are equal.

    Returns:
        ``pairs`` (pairs with two or more answers), ``agree`` (of them, all equal) and ``rate``
        (``agree / pairs``; NaN when ``pairs == 0``).
    """
    by_pair: dict[str, list[str]] = defaultdict(list)
    for r in rows:
        if r["choice"] != "skip":
            by_pair[r["key"]].append(r["choice"])
    multi = [choices for choices in by_pair.values() if len(choices) >= 2]
    agree = sum(len(set(choices)) == 1 for choices in multi)
    return {
        "pairs": len(multi),
        "agree": agree,
        "rate": agree / len(multi) if multi else float("nan"),
    }


def agreement_text(agree: Mapping[str, Any]) -> str:
    """One line for :func:`agreement`'s figures, e.g. ``agreement 0.75 on 4 shared pairs``.

    Example:
        >>> agreement_text({"pairs": 0, "agree": 0, "rate": float("nan")})
        'no pair labelled by two annotators'
        >>> agreement_text({"pairs": 4, "agree": 3, "rate": 0.75})
        'agreement 0.75 on 4 shared pairs'
    """
    if not agree["pairs"]:
        return "no pair labelled by two annotators"
    return f"agreement {agree['rate']:.2f} on {agree['pairs']} shared pairs"
