"""Large CPU float32 products on oneDNN: a drop-in ``nn.Linear`` and ``torch.baddbmm``.

PyTorch's CPU wheels compute a float32 ``nn.Linear`` with MKL's GEMM. On AMD processors MKL
takes its AVX2 kernels even where the processor has AVX-512, while oneDNN (also inside every
CPU wheel) chooses its kernels from the instruction set alone. A 256x256 hidden layer at batch
256, the product that dominates an actor-critic update, then runs about twice as fast on oneDNN
(``benchmarks/bench_linear.py`` prints both rates, the SAC update time and the reward
ensemble's training step with each).

:class:`Linear` sends a product through oneDNN when it is large enough for oneDNN's fixed cost
per call (about 15 us) to pay off (``rows * in * out >= 2**22``), the tensors are float32 on the
CPU, and the ``mkldnn::_linear_pointwise`` operator exists; everything else (small products,
GPUs, other dtypes) is ``nn.functional.linear``. The backward pass computes the same three
products as ``nn.Linear``'s, through the same choice. When autograd records the backward pass
itself (``create_graph=True``, as MRN's meta-gradient needs), the backward uses ordinary
differentiable torch products, so higher derivatives are exact.

:func:`baddbmm` does the same for the reward ensemble's batched layers
(``bias + h @ weight`` with a member dimension): oneDNN has no batched call, so it runs one
product per member inside one autograd node, and the ensemble stays one tensor.

The results equal ``nn.Linear``'s and ``torch.baddbmm``'s up to float32 rounding (a different
summation order).
:func:`set_enabled` turns the oneDNN path off for the whole process, as does the environment
variable ``PBRL_GYM_ONEDNN=0`` set before the first import.

Example:
    >>> import torch
    >>> layer = Linear(256, 256)
    >>> x = torch.randn(256, 256)
    >>> bool(torch.allclose(layer(x), torch.nn.functional.linear(x, layer.weight, layer.bias),
    ...                     atol=1e-4))
    True
"""

from __future__ import annotations

import os

import torch
from torch import nn

__all__ = ["Linear", "baddbmm", "linear", "matmul", "onednn_available", "set_enabled"]

MIN_MULTIPLY_ADDS = 1 << 22
"""Products with fewer multiply-adds than this stay on ``torch.mm``/``nn.functional.linear``."""

_op = getattr(getattr(torch.ops, "mkldnn", None), "_linear_pointwise", None)
_available: bool | None = None
_enabled = os.environ.get("PBRL_GYM_ONEDNN", "1") != "0"


def onednn_available() -> bool:
    """Whether this torch build has oneDNN's linear operator (CPU wheels do)."""
    global _available
    if _available is None:
        try:
            ok = torch.backends.mkldnn.is_available() and _op is not None
            if ok:  # the operator resolves lazily; one tiny call proves it is there
                _op(torch.ones(1, 1), torch.ones(1, 1), None, "none", [], "")
        except (RuntimeError, AttributeError):
            ok = False
        _available = bool(ok)
    return _available


def set_enabled(enabled: bool) -> bool:
    """Turn the oneDNN path on or off for the whole process; returns the previous setting."""
    global _enabled
    previous, _enabled = _enabled, bool(enabled)
    return previous


def _use_onednn(a: torch.Tensor, b: torch.Tensor, rows: int, inner: int, cols: int) -> bool:
    return (
        _enabled
        and rows * inner * cols >= MIN_MULTIPLY_ADDS
        and a.device.type == "cpu"
        and a.dtype == torch.float32
        and b.dtype == torch.float32
        and onednn_available()
    )


def matmul(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """``a @ b`` for ``a: (m, k)``, ``b: (k, n)``, on oneDNN when the product is large.

    Not differentiable on the oneDNN path (it is what :class:`Linear`'s backward calls)."""
    if _use_onednn(a, b, a.shape[0], a.shape[1], b.shape[1]):
        return _op(a, b.t(), None, "none", [], "")
    return torch.mm(a, b)


class _OneDNNLinear(torch.autograd.Function):
    """``x @ weight.T + bias`` on oneDNN, with the backward products on oneDNN too."""

    @staticmethod
    def forward(x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor | None) -> torch.Tensor:
        return _op(x, weight, bias, "none", [], "")

    @staticmethod
    def setup_context(ctx, inputs, output) -> None:  # noqa: ANN001 - autograd's signature
        x, weight, bias = inputs
        ctx.save_for_backward(x, weight)
        ctx.has_bias = bias is not None

    @staticmethod
    def backward(ctx, grad: torch.Tensor):  # noqa: ANN001, ANN205 - autograd's signature
        x, weight = ctx.saved_tensors
        mm = torch.mm if torch.is_grad_enabled() else matmul  # create_graph: differentiable
        need_x, need_w, need_b = ctx.needs_input_grad
        grad_x = mm(grad, weight) if need_x else None
        grad_w = mm(grad.t(), x) if need_w else None
        grad_b = grad.sum(0) if ctx.has_bias and need_b else None
        return grad_x, grad_w, grad_b


def linear(x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor | None = None) -> torch.Tensor:
    """``nn.functional.linear(x, weight, bias)``, on oneDNN when the product is large.

    Args:
        x: ``(..., in_features)``.
        weight: ``(out_features, in_features)``.
        bias: ``(out_features,)`` or ``None``.
    """
    out_features, in_features = weight.shape
    rows = x.numel() // in_features if in_features else 0
    if (
        x.dim() < 2
        or (bias is not None and bias.dtype != torch.float32)
        or not _use_onednn(x, weight, rows, in_features, out_features)
    ):
        return nn.functional.linear(x, weight, bias)
    flat = x.reshape(rows, in_features)
    y = _OneDNNLinear.apply(flat, weight, bias)
    return y.reshape(*x.shape[:-1], out_features)


class _OneDNNBaddbmm(torch.autograd.Function):
    """``bias + h @ weight`` per member on oneDNN, backward products on oneDNN too."""

    @staticmethod
    def forward(bias: torch.Tensor, h: torch.Tensor, weight: torch.Tensor) -> torch.Tensor:
        members = weight.shape[0]
        return torch.stack(
            [_op(h[m], weight[m].t(), bias[m, 0], "none", [], "") for m in range(members)]
        )

    @staticmethod
    def setup_context(ctx, inputs, output) -> None:  # noqa: ANN001 - autograd's signature
        _, h, weight = inputs
        ctx.save_for_backward(h, weight)

    @staticmethod
    def backward(ctx, grad: torch.Tensor):  # noqa: ANN001, ANN205 - autograd's signature
        h, weight = ctx.saved_tensors
        need_b, need_h, need_w = ctx.needs_input_grad
        mm = torch.mm if torch.is_grad_enabled() else matmul  # create_graph: differentiable
        members = range(weight.shape[0])
        grad_h = torch.stack([mm(grad[m], weight[m].t()) for m in members]) if need_h else None
        grad_w = torch.stack([mm(h[m].t(), grad[m]) for m in members]) if need_w else None
        grad_b = grad.sum(1, keepdim=True) if need_b else None
        return grad_b, grad_h, grad_w


def baddbmm(bias: torch.Tensor, h: torch.Tensor, weight: torch.Tensor) -> torch.Tensor:
    """``torch.baddbmm(bias, h, weight)`` for a member dimension, on oneDNN when large.

    Args:
        bias: ``(M, 1, out)``.
        h: ``(M, N, in)`` (an expanded view of one ``(N, in)`` tensor is fine).
        weight: ``(M, in, out)``.

    Returns:
        ``(M, N, out)``.
    """
    members, rows, inner = h.shape
    if (
        bias.shape != (members, 1, weight.shape[2])
        or bias.dtype != torch.float32
        or not _use_onednn(h, weight, rows, inner, weight.shape[2])
    ):
        return torch.baddbmm(bias, h, weight)
    return _OneDNNBaddbmm.apply(bias, h, weight)


class Linear(nn.Linear):
    """``nn.Linear`` with :func:`linear`'s product; same parameters and ``state_dict`` keys.

    Example:
        >>> layer = Linear(3, 2)
        >>> sorted(layer.state_dict())
        ['bias', 'weight']
    """

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return linear(x, self.weight, self.bias)
