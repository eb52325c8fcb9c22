"""Preference losses as pure functions.

All functions take segment returns predicted by the reward model and preference labels in
pbrl-gym's convention: ``label`` is the probability that segment 1 is preferred (0.0: segment 0
preferred, 1.0: segment 1 preferred, 0.5: indifferent).
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F

__all__ = [
    "smooth_labels",
    "pmr_loss",
    "bradley_terry_loss",
    "pseudo_label_loss",
    "preference_logits",
    "optimal_margin",
]


def smooth_labels(labels: torch.Tensor, margin: float) -> torch.Tensor:
    """Eq. (5) of the STAR paper: ``y_smooth = (1 - eps) * y + eps * (1 - y)``.

    Args:
        labels: ``(...)`` probabilities that segment 1 is preferred.
        margin: The margin ``eps`` in ``[0, 0.5)``.

    Returns:
        ``(...)`` smoothed probabilities; 0.5 stays 0.5.
    """
    return (1.0 - margin) * labels + margin * (1.0 - labels)


def preference_logits(returns0: torch.Tensor, returns1: torch.Tensor) -> torch.Tensor:
    """Logit of ``P[sigma1 > sigma0]`` under Bradley-Terry (Eq. (1)): ``R1 - R0``."""
    return returns1 - returns0


def pmr_loss(
    returns0: torch.Tensor,
    returns1: torch.Tensor,
    labels: torch.Tensor,
    margin: float,
) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """Preference margin regularisation loss, Eq. (6) of the STAR paper.

    Cross-entropy between the smoothed label distribution and the Bradley-Terry preference
    probability. Its minimiser for a pair labelled ``y=0`` has ``R0 - R1 = log((1-eps)/eps)``
    (Eq. (7)) instead of the unbounded optimum of plain Bradley-Terry.

    Args:
        returns0: ``(...)`` predicted returns of segments 0 (sum of per-step rewards).
        returns1: ``(...)`` predicted returns of segments 1.
        labels: ``(...)`` probability that segment 1 is preferred.
        margin: ``eps``; 0 gives the plain Bradley-Terry loss of Eq. (2).

    Returns:
        ``(loss, info)``: the scalar mean loss, and per-element ``correct`` flags (``NaN`` where
        the label is 0.5, which has no right answer).
    """
    logits = preference_logits(returns0, returns1)
    target = smooth_labels(labels, margin)
    loss = F.binary_cross_entropy_with_logits(logits, target)
    decided = labels != 0.5
    correct = ((logits > 0) == (labels > 0.5)).float()
    correct = torch.where(decided, correct, torch.full_like(correct, float("nan")))
    return loss, {"correct": correct}


def bradley_terry_loss(
    returns0: torch.Tensor, returns1: torch.Tensor, labels: torch.Tensor
) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """Plain Bradley-Terry cross-entropy, Eq. (2): :func:`pmr_loss` with ``margin=0``."""
    return pmr_loss(returns0, returns1, labels, 0.0)


def pseudo_label_loss(
    returns0: torch.Tensor,
    returns1: torch.Tensor,
    teacher_logits: torch.Tensor,
    threshold: float,
) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """Semi-supervised loss on unlabelled pairs (SURF, Park et al. 2022, Eq. (4)).

    Every pair whose predicted preference ``sigmoid(teacher_logits)`` is at least ``threshold``
    confident either way gets that side as a hard label; the loss is the Bradley-Terry
    cross-entropy of ``returns0``/``returns1`` against it times that indicator, averaged over
    *all* pairs (Eq. (4)'s expectation over the unlabelled pairs, and SURF's code,
    ``mean(CE * mask)``), so that the term weighs less while few predictions are confident. The
    labels carry no gradient (``teacher_logits`` is detached).

    Args:
        returns0: ``(...)`` predicted returns of segments 0 (e.g. of temporally cropped segments).
        returns1: ``(...)`` predicted returns of segments 1.
        teacher_logits: ``(...)`` logits ``R1 - R0`` that the labels are read from (e.g. of the
            whole segments).
        threshold: Confidence in ``(0.5, 1)`` a prediction needs to become a label.

    Returns:
        ``(loss, info)``: the scalar loss (0 when no pair is confident enough) and ``kept``, the
        ``(...)`` float mask of the pairs that got a label.
    """
    teacher = teacher_logits.detach()
    keep = (torch.sigmoid(teacher.abs()) >= threshold).float()
    labels = (teacher > 0).float()
    per_pair = F.binary_cross_entropy_with_logits(
        preference_logits(returns0, returns1), labels, reduction="none"
    )
    loss = (per_pair * keep).mean()
    return loss, {"kept": keep}


def optimal_margin(margin: float) -> float:
    """The return gap ``log((1-eps)/eps)`` that minimises the PMR loss (Eq. (7))."""
    if not 0.0 < margin < 0.5:
        return math.inf
    return math.log((1.0 - margin) / margin)
