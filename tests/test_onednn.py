"""pbrl_gym.onednn: products equal to nn.Linear's and torch.baddbmm's, gradients included."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest
import torch
from torch import nn
from torch.profiler import ProfilerActivity, profile

from agents.common.networks import mlp
from pbrl_gym import onednn as lin

pytestmark = pytest.mark.skipif(not lin.onednn_available(), reason="torch built without oneDNN")


def _pair(in_dim: int = 256, out_dim: int = 256, seed: int = 0) -> tuple[lin.Linear, nn.Linear]:
    torch.manual_seed(seed)
    fast = lin.Linear(in_dim, out_dim)
    ref = nn.Linear(in_dim, out_dim)
    ref.load_state_dict(fast.state_dict())
    return fast, ref


def _ops(fn) -> set[str]:
    with profile(activities=[ProfilerActivity.CPU]) as prof:
        fn()
    return {e.key for e in prof.key_averages()}


def test_large_products_take_onednn_and_small_ones_do_not():
    fast, _ = _pair()
    big, small = torch.randn(256, 256), torch.randn(8, 256)
    assert "mkldnn::_linear_pointwise" in _ops(lambda: fast(big))
    assert "mkldnn::_linear_pointwise" not in _ops(lambda: fast(small))
    previous = lin.set_enabled(False)
    try:
        assert "mkldnn::_linear_pointwise" not in _ops(lambda: fast(big))
    finally:
        lin.set_enabled(previous)


def test_backward_products_take_onednn():
    fast, _ = _pair()
    x = torch.randn(256, 256, requires_grad=True)
    y = fast(x)
    ops = _ops(lambda: y.sum().backward())
    assert "mkldnn::_linear_pointwise" in ops
    assert "aten::mm" not in ops


def test_forward_and_all_gradients_equal_nn_linear():
    fast, ref = _pair(200, 300)
    x = torch.randn(512, 200)
    xf, xr = x.clone().requires_grad_(), x.clone().requires_grad_()
    g = torch.randn(512, 300)
    yf, yr = fast(xf), ref(xr)
    torch.testing.assert_close(yf, yr, rtol=1e-5, atol=1e-4)
    (yf * g).sum().backward()
    (yr * g).sum().backward()
    torch.testing.assert_close(xf.grad, xr.grad, rtol=1e-5, atol=1e-4)
    torch.testing.assert_close(fast.weight.grad, ref.weight.grad, rtol=1e-5, atol=1e-3)
    torch.testing.assert_close(fast.bias.grad, ref.bias.grad, rtol=1e-5, atol=1e-3)


def test_frozen_weights_get_no_gradient_and_inputs_still_do():
    fast, ref = _pair()
    fast.requires_grad_(False)
    ref.requires_grad_(False)
    xf = torch.randn(256, 256, requires_grad=True)
    xr = xf.detach().clone().requires_grad_()
    fast(xf).pow(2).sum().backward()
    ref(xr).pow(2).sum().backward()
    assert fast.weight.grad is None and fast.bias.grad is None
    torch.testing.assert_close(xf.grad, xr.grad, rtol=1e-5, atol=1e-3)


def test_second_derivatives_equal_nn_linear():
    """A gradient built with create_graph=True differentiates again (MRN's meta-gradient)."""
    results = []
    for layer in _pair():
        x = torch.randn(256, 256, generator=torch.Generator().manual_seed(1))
        (gw,) = torch.autograd.grad(layer(x).pow(2).sum(), layer.weight, create_graph=True)
        (gb,) = torch.autograd.grad(gw.pow(2).sum(), layer.bias)
        results.append(gb)
    torch.testing.assert_close(results[0], results[1], rtol=1e-4, atol=1e-2)
    assert results[0].abs().max() > 0


def test_non_contiguous_and_batched_inputs():
    fast, ref = _pair()
    x = torch.randn(256, 512)[:, ::2]  # a strided view
    torch.testing.assert_close(fast(x), ref(x), rtol=1e-5, atol=1e-4)
    x3 = torch.randn(4, 64, 256)
    assert fast(x3).shape == (4, 64, 256)
    torch.testing.assert_close(fast(x3), ref(x3), rtol=1e-5, atol=1e-4)


def test_other_dtypes_and_no_bias_fall_back_or_match():
    torch.manual_seed(0)
    layer = lin.Linear(256, 256, bias=False)
    x = torch.randn(256, 256)
    torch.testing.assert_close(layer(x), x @ layer.weight.t(), rtol=1e-5, atol=1e-4)
    double = lin.Linear(256, 256).double()
    xd = torch.randn(256, 256, dtype=torch.float64)
    assert "mkldnn::_linear_pointwise" not in _ops(lambda: double(xd))
    torch.testing.assert_close(double(xd), nn.functional.linear(xd, double.weight, double.bias))


def test_state_dict_is_nn_linears():
    fast, _ = _pair(3, 2)
    plain = nn.Sequential(nn.Linear(4, 256), nn.ReLU(), nn.Linear(256, 1))
    net = mlp(4, 1, (256,))
    net.load_state_dict(plain.state_dict())  # same keys and shapes as an nn.Linear MLP
    x = torch.randn(64, 4)
    torch.testing.assert_close(net(x), plain(x))
    assert isinstance(fast, nn.Linear)


@pytest.mark.parametrize(("value", "enabled"), [("0", "False"), ("1", "True")])
def test_environment_variable_sets_the_default(value, enabled):
    code = "from pbrl_gym import onednn; print(onednn.set_enabled(True))"
    env = {**os.environ, "PBRL_GYM_ONEDNN": value}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert out.stdout.strip() == enabled, out.stderr


def _ensemble(members: int = 3, rows: int = 2048, inner: int = 64, out: int = 256, seed: int = 0):
    gen = torch.Generator().manual_seed(seed)
    bias = torch.randn(members, 1, out, generator=gen)
    h = torch.randn(members, rows, inner, generator=gen)
    weight = torch.randn(members, inner, out, generator=gen) / inner**0.5
    return bias, h, weight


def test_baddbmm_and_its_gradients_equal_torch_baddbmm():
    bias, h, weight = _ensemble()
    leaves = [[t.clone().requires_grad_() for t in (bias, h, weight)] for _ in range(2)]
    g = torch.randn(3, 2048, 256, generator=torch.Generator().manual_seed(1))
    ours, ref = lin.baddbmm(*leaves[0]), torch.baddbmm(*leaves[1])
    assert "mkldnn::_linear_pointwise" in _ops(lambda: lin.baddbmm(bias, h, weight))
    torch.testing.assert_close(ours, ref, rtol=1e-5, atol=1e-4)
    (ours * g).sum().backward()
    (ref * g).sum().backward()
    for a, b in zip(leaves[0], leaves[1], strict=True):
        torch.testing.assert_close(a.grad, b.grad, rtol=1e-5, atol=1e-3)


def test_baddbmm_takes_an_expanded_input_and_small_products_fall_back():
    bias, h, weight = _ensemble()
    shared = h[0].unsqueeze(0).expand(3, -1, -1)  # one input for every member
    torch.testing.assert_close(
        lin.baddbmm(bias, shared, weight), torch.baddbmm(bias, shared, weight), rtol=1e-5, atol=1e-4
    )
    small = _ensemble(rows=8)
    assert "mkldnn::_linear_pointwise" not in _ops(lambda: lin.baddbmm(*small))
    torch.testing.assert_close(lin.baddbmm(*small), torch.baddbmm(*small))


def test_baddbmm_second_derivatives_equal_torch_baddbmm():
    results = []
    for fn in (lin.baddbmm, torch.baddbmm):
        bias, h, weight = (t.requires_grad_() for t in _ensemble(rows=1024))
        (gw,) = torch.autograd.grad(fn(bias, h, weight).pow(2).sum(), weight, create_graph=True)
        (gb,) = torch.autograd.grad(gw.pow(2).sum(), bias)
        results.append(gb)
    torch.testing.assert_close(results[0], results[1], rtol=1e-4, atol=1e-1)
    assert results[0].abs().max() > 0
