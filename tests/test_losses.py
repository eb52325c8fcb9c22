from __future__ import annotations

import math

import pytest
import torch

from pbrl_gym.losses import bradley_terry_loss, optimal_margin, pmr_loss, smooth_labels


def test_smoothing_matches_eq5():
    y = torch.tensor([0.0, 1.0, 0.5])
    torch.testing.assert_close(smooth_labels(y, 0.1), torch.tensor([0.1, 0.9, 0.5]))


def test_margin_zero_is_bradley_terry():
    r0, r1 = torch.randn(8), torch.randn(8)
    y = torch.tensor([0.0, 1.0] * 4)
    a, _ = pmr_loss(r0, r1, y, 0.0)
    b, _ = bradley_terry_loss(r0, r1, y)
    manual = -(
        (1 - y) * torch.log(torch.sigmoid(r0 - r1)) + y * torch.log(torch.sigmoid(r1 - r0))
    ).mean()
    torch.testing.assert_close(a, b)
    torch.testing.assert_close(a, manual)


@pytest.mark.parametrize("eps", [0.05, 0.1, 0.2])
def test_pmr_optimum_is_the_bounded_margin(eps):
    # Eq. (7): minimising the PMR loss over a free return gap gives log((1-eps)/eps).
    gap = torch.zeros(1, requires_grad=True)
    opt = torch.optim.LBFGS([gap], lr=1.0, max_iter=200)
    y = torch.zeros(1)  # segment 0 preferred

    def closure():
        opt.zero_grad()
        loss, _ = pmr_loss(gap, torch.zeros(1), y, eps)
        loss.backward()
        return loss

    opt.step(closure)
    assert gap.item() == pytest.approx(math.log((1 - eps) / eps), abs=1e-3)
    assert optimal_margin(eps) == pytest.approx(math.log((1 - eps) / eps))


def test_plain_bt_gradient_never_vanishes_but_pmr_pushes_back():
    big_gap = torch.tensor([10.0], requires_grad=True)
    loss, _ = pmr_loss(big_gap, torch.zeros(1), torch.zeros(1), 0.05)
    loss.backward()
    assert big_gap.grad.item() > 0  # past the margin, PMR pulls the gap back down
    big_gap.grad = None
    loss, _ = bradley_terry_loss(big_gap, torch.zeros(1), torch.zeros(1))
    loss.backward()
    assert big_gap.grad.item() < 0  # plain BT keeps widening it


def test_accuracy_flags_ignore_ties():
    _, info = pmr_loss(
        torch.tensor([1.0, 0.0, 0.0]),
        torch.tensor([0.0, 1.0, 0.0]),
        torch.tensor([0.0, 0.0, 0.5]),
        0.05,
    )
    c = info["correct"]
    assert c[0] == 1 and c[1] == 0 and torch.isnan(c[2])


def test_pseudo_labels_keep_only_confident_pairs_and_push_them_their_way():
    from pbrl_gym.losses import pseudo_label_loss

    teacher = torch.tensor([6.0, -6.0, 0.5, -0.2])  # sigmoid: 0.998, 0.002, 0.62, 0.45
    r0 = torch.zeros(4, requires_grad=True)
    r1 = torch.zeros(4, requires_grad=True)
    loss, info = pseudo_label_loss(r0, r1, teacher, threshold=0.99)
    assert info["kept"].tolist() == [1.0, 1.0, 0.0, 0.0]
    # BCE at logit 0 for the two kept, averaged over all four pairs (SURF's mean(CE * mask))
    assert loss.item() == pytest.approx(math.log(2.0) * 2 / 4)
    loss.backward()
    assert r1.grad[0] < 0 < r1.grad[1]  # descent raises R1 where segment 1 was predicted better
    assert r0.grad[0] > 0 > r0.grad[1]
    assert r0.grad[2:].abs().sum() == 0 and r1.grad[2:].abs().sum() == 0
    none, info = pseudo_label_loss(r0, r1, torch.tensor([0.1, -0.1, 0.0, 0.3]), threshold=0.99)
    assert none.item() == 0.0 and info["kept"].sum() == 0
