"""pbrl_gym.ensemble: one batched pass equals each member's own MLP."""

from __future__ import annotations

import torch
from torch import nn

from pbrl_gym.ensemble import EnsembleMLP


def _member(net: EnsembleMLP, m: int, x: torch.Tensor) -> torch.Tensor:
    """Member ``m`` evaluated on its own, layer by layer: ``x: (N, D) -> (N,)``."""
    h = x
    last = len(net.weights) - 1
    for i, (w, b) in enumerate(zip(net.weights, net.biases, strict=True)):
        h = h @ w[m] + b[m]
        h = torch.tanh(h) if i == last else nn.functional.leaky_relu(h)
    return h.squeeze(-1)


def test_batched_pass_equals_each_member_alone():
    net = EnsembleMLP(7, (32, 16), members=4, generator=torch.Generator().manual_seed(0))
    x = torch.randn(4, 50, 7, generator=torch.Generator().manual_seed(1))
    out = net(x)
    assert out.shape == (4, 50)
    for m in range(4):
        torch.testing.assert_close(out[m], _member(net, m, x[m]))
    assert out.abs().max() <= 1.0  # tanh output
    assert not torch.allclose(out[0], out[1])  # members start from different weights


def test_shared_2d_input_goes_to_every_member():
    net = EnsembleMLP(5, (8,), members=3, generator=torch.Generator().manual_seed(2))
    x = torch.randn(10, 5, generator=torch.Generator().manual_seed(3))
    torch.testing.assert_close(net(x), net(x.expand(3, -1, -1)))


def test_same_generator_seed_gives_the_same_weights():
    a, b = (EnsembleMLP(5, (8,), 2, torch.Generator().manual_seed(9)) for _ in range(2))
    for pa, pb in zip(a.parameters(), b.parameters(), strict=True):
        assert torch.equal(pa, pb)
    assert a.weights[0].shape == (2, 5, 8) and a.biases[1].shape == (2, 1, 1)


def test_gradients_reach_every_member_separately():
    net = EnsembleMLP(4, (8,), members=3, generator=torch.Generator().manual_seed(4))
    out = net(torch.randn(6, 4, generator=torch.Generator().manual_seed(5)))
    out[1].sum().backward()  # only member 1's output
    grads = net.weights[0].grad
    assert grads[1].abs().sum() > 0
    assert torch.count_nonzero(grads[0]) == 0 and torch.count_nonzero(grads[2]) == 0
