"""Fast float32 inference of a trained reward ensemble, without torch.

:class:`EnsembleInference` holds a NumPy copy of the ensemble's weights with the input
normalisation folded into the first layer, and evaluates it in two ways:

- one step (:meth:`EnsembleInference.step_reward`): a single compiled kernel (numba) runs the
  whole ensemble on one ``(obs, act)`` row and returns the mean reward as a float, with no
  allocation, no concatenation and no BLAS thread hand-off. Without numba the same arithmetic
  runs as a few NumPy calls.
- many rows (:meth:`EnsembleInference.members`, :meth:`EnsembleInference.mean_rewards`,
  :meth:`EnsembleInference.relabel`): the first layer of all members is one ``(D, M*H)``
  matrix product, every later layer one batched ``matmul``.

Both give the torch model's outputs (:class:`~pbrl_gym.ensemble.EnsembleMLP`) up to float32
rounding. numba is optional (the ``fast`` extra, ``pip install -e '.[fast]'``);
:data:`HAVE_NUMBA` says whether the compiled kernel is in use.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from pbrl_gym._blas import single_threaded
from pbrl_gym.errors import ConfigError

__all__ = ["EnsembleInference", "HAVE_NUMBA", "LEAK"]

LEAK = 0.01
"""Negative slope of the leaky ReLU between hidden layers (``torch``'s default)."""

try:  # pragma: no cover - exercised in whichever form is installed
    import numba
except ImportError:  # pragma: no cover
    numba = None

HAVE_NUMBA = numba is not None
"""True when numba is installed and :meth:`EnsembleInference.step_reward` runs compiled."""


def _add_rows(out, x, w):  # pragma: no cover - compiled by numba
    """``out += x @ w`` for one row ``x: (K,)`` and ``w: (K, N)``, four rows of ``w`` per pass
    over ``out`` (a quarter of the loads and stores of ``out`` of one row at a time)."""
    n = w.shape[0]
    k = 0
    while k + 4 <= n:
        a0, a1, a2, a3 = x[k], x[k + 1], x[k + 2], x[k + 3]
        w0, w1, w2, w3 = w[k], w[k + 1], w[k + 2], w[k + 3]
        for j in range(out.shape[0]):
            out[j] += a0 * w0[j] + a1 * w1[j] + a2 * w2[j] + a3 * w3[j]
        k += 4
    while k < n:
        a = x[k]
        wk = w[k]
        for j in range(out.shape[0]):
            out[j] += a * wk[j]
        k += 1


def _step_kernel(obs, act, w0, b0, ws, bs, shift):  # pragma: no cover - compiled by numba
    """Mean shifted reward of one row ``(obs, act)``; arguments as in :class:`EnsembleInference`.

    ``w0: (D, M*H1)``, ``b0: (M*H1,)``, ``ws``/``bs``: tuples of the later layers'
    ``(M, fan_in, fan_out)`` weights and ``(M, fan_out)`` biases, ``shift: (M,)``.
    """
    h0 = b0.copy()
    n_obs, n_act = obs.shape[0], act.shape[0]
    _add_rows(h0, obs, w0[:n_obs])  # first layer, one weight row per input feature
    _add_rows(h0, act, w0[n_obs : n_obs + n_act])  # the absorbing flag's row: the flag is 0
    for j in range(h0.shape[0]):
        if h0[j] < 0.0:
            h0[j] *= 0.01
    m = shift.shape[0]
    width = h0.shape[0] // m
    last = len(ws) - 1
    total = 0.0
    for mm in range(m):
        h = h0[mm * width : (mm + 1) * width]
        i = 0
        for w in ws:
            out = bs[i][mm].copy()
            _add_rows(out, h, w[mm])
            if i < last:
                for j in range(out.shape[0]):
                    if out[j] < 0.0:
                        out[j] *= 0.01
            h = out
            i += 1
        total += np.tanh(h[0]) - shift[mm]
    return total / m


if numba is not None:
    _add_rows = numba.njit(cache=True, nogil=True, fastmath=True)(_add_rows)
    _step_kernel = numba.njit(cache=True, nogil=True, fastmath=True)(_step_kernel)


class EnsembleInference:
    """NumPy float32 copy of an ensemble of MLPs ``D -> H1 -> ... -> 1`` with tanh output.

    Hidden layers use a leaky ReLU (slope :data:`LEAK`). Inputs are standardised as
    ``((x - input_mean) / input_std) * input_mask`` except for absorbing rows (last feature
    ``> 0.5``), whose other features are zero; outputs are shifted by the absorbing row's raw
    reward, so an absorbing step is worth exactly 0.

    Args:
        weights: Per layer, ``(M, fan_in, fan_out)`` weights (member-first, as
            :class:`~pbrl_gym.ensemble.EnsembleMLP` holds them).
        biases: Per layer, ``(M, 1, fan_out)`` biases.
        input_mean: ``(D,)`` shift of the raw features.
        input_std: ``(D,)`` scale of the raw features.
        input_mask: ``(D,)`` 0/1 mask applied after standardising (0 drops a feature).

    Raises:
        ConfigError: Layers that do not chain, or a last layer wider than 1.

    Example:
        >>> rng = np.random.default_rng(0)
        >>> w = [rng.normal(size=(2, 4, 8)), rng.normal(size=(2, 8, 1))]
        >>> b = [np.zeros((2, 1, 8)), np.zeros((2, 1, 1))]
        >>> inf = EnsembleInference(w, b, np.zeros(4), np.ones(4), np.ones(4))
        >>> inf.mean_rewards(np.zeros((5, 3)), np.zeros((5, 0))).shape
        (5,)
    """

    def __init__(
        self,
        weights: Sequence[np.ndarray],
        biases: Sequence[np.ndarray],
        input_mean: np.ndarray,
        input_std: np.ndarray,
        input_mask: np.ndarray,
    ) -> None:
        w = [np.asarray(x, np.float32) for x in weights]
        b = [np.asarray(x, np.float32) for x in biases]
        for i, (wi, bi) in enumerate(zip(w, b, strict=True)):
            if i and wi.shape[1] != w[i - 1].shape[2] or bi.shape != (len(wi), 1, wi.shape[2]):
                raise ConfigError(
                    f"EnsembleInference: layer {i} has weights {wi.shape} and biases {bi.shape} "
                    "after a layer of shape "
                    f"{w[i - 1].shape if i else None}; expected (M, fan_in, fan_out) weights "
                    "whose fan_in is the previous fan_out, and (M, 1, fan_out) biases"
                )
        if w[-1].shape[2] != 1:
            raise ConfigError(
                f"EnsembleInference: the last layer must have 1 output; got {w[-1].shape}"
            )
        m, d, h = w[0].shape
        self.members_count = m
        """Ensemble size ``M``."""
        self.in_dim = d
        """Input features per row ``D`` (observation, action and the absorbing flag)."""
        mean = np.asarray(input_mean, np.float32)
        scale = (np.asarray(input_mask, np.float32) / np.asarray(input_std, np.float32))[:, None]
        # ((x - mu) / sd * mask) @ W = x @ (W * mask / sd) - mu @ (W * mask / sd)
        w0 = w[0].transpose(1, 0, 2).reshape(d, m * h) * scale
        self._w0 = np.ascontiguousarray(w0, np.float32)
        self._b0 = (b[0].reshape(1, m * h) - mean[None, :] @ w0).astype(np.float32)
        self._mean = mean
        self._w = [np.ascontiguousarray(x) for x in w[1:]]
        self._b = [np.ascontiguousarray(x) for x in b[1:]]
        self._hidden = h
        absorbing = np.zeros((1, d), np.float32)
        absorbing[0, -1] = 1.0
        self._shift = np.zeros(m, np.float32)
        self._shift = self.members(absorbing)[:, 0].astype(np.float32)
        self._w0_flat = self._w0  # (D, M*H1), the kernel's first layer
        self._b0_flat = np.ascontiguousarray(self._b0[0])
        self._ws = tuple(self._w)
        self._bs = tuple(np.ascontiguousarray(x[:, 0, :]) for x in self._b)

    @property
    def absorbing_reward(self) -> np.ndarray:
        """``(M,)`` raw reward of the absorbing state for each member."""
        return self._shift.copy()

    def members(self, x: np.ndarray) -> np.ndarray:
        """Raw (unshifted) member rewards of step features ``x: (N, D)`` -> ``(M, N)``."""
        x = np.asarray(x, np.float32)
        n = x.shape[0]
        absorbing = x[:, -1] > 0.5
        if absorbing.any():  # the folded normalisation maps the mean features to zero
            x = x.copy()
            x[absorbing, :-1] = self._mean[:-1]
        m, width = self.members_count, self._hidden
        h = x @ self._w0
        h += self._b0
        if n == 1:
            h = h.reshape(m, 1, width)
        else:
            h = np.ascontiguousarray(h.reshape(n, m, width).transpose(1, 0, 2))
        np.maximum(h, LEAK * h, out=h)
        last = len(self._w) - 1
        for i, (w, b) in enumerate(zip(self._w, self._b, strict=True)):
            h = np.matmul(h, w)
            h += b
            if i == last:
                np.tanh(h, out=h)
            else:
                np.maximum(h, LEAK * h, out=h)
        return h[..., 0]

    def member_rewards(self, x: np.ndarray) -> np.ndarray:
        """Shifted member rewards of step features ``x: (N, D)`` -> ``(M, N)``."""
        return self._rows(x) - self._shift[:, None]

    def _rows(self, x: np.ndarray) -> np.ndarray:
        # From a few rows on OpenBLAS would split the products over busy cores (pbrl_gym._blas);
        # one or two rows are matrix-vector products that it keeps on one thread anyway.
        return self.members(x) if x.shape[0] <= 2 else single_threaded(self.members, x)

    def mean_rewards(
        self, obs_feat: np.ndarray, act_feat: np.ndarray, return_std: bool = False
    ) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
        """Ensemble mean of non-absorbing rows ``(B, obs_dim)``, ``(B, act_dim)`` -> ``(B,)``.

        With ``return_std`` also the ``(B,)`` standard deviation over members.
        """
        n = obs_feat.shape[0]
        x = np.concatenate(
            (obs_feat, act_feat, np.zeros((n, 1), np.float32)), axis=1, dtype=np.float32
        )
        r = self._rows(x) - self._shift[:, None]
        mean = r.mean(axis=0)
        if return_std:
            return mean, r.std(axis=0)
        return mean

    def step_reward(self, obs_feat: np.ndarray, act_feat: np.ndarray) -> float:
        """Ensemble mean reward of one non-absorbing row ``(obs_dim,)``, ``(act_dim,)``.

        The per-step path of the wrappers: one compiled call with numba, else NumPy.
        """
        if HAVE_NUMBA:
            return float(
                _step_kernel(
                    np.asarray(obs_feat, np.float32),
                    np.asarray(act_feat, np.float32),
                    self._w0_flat,
                    self._b0_flat,
                    self._ws,
                    self._bs,
                    self._shift,
                )
            )
        return float(self.mean_rewards(obs_feat[None], act_feat[None])[0])

    def relabel(
        self, obs_feat: np.ndarray, act_feat: np.ndarray, chunk_size: int = 1024
    ) -> np.ndarray:
        """Ensemble mean of many non-absorbing rows, ``chunk_size`` rows per pass -> ``(N,)``.

        Uses every BLAS thread (large products split well); equal to :meth:`mean_rewards` up to
        float32 rounding.
        """
        n = obs_feat.shape[0]
        out = np.empty(n, np.float32)
        x = np.zeros((min(chunk_size, n), self.in_dim), np.float32)
        do = obs_feat.shape[1]
        for start in range(0, n, chunk_size):
            stop = min(start + chunk_size, n)
            rows = x[: stop - start]
            rows[:, :do] = obs_feat[start:stop]
            rows[:, do:-1] = act_feat[start:stop]
            r = self.members(rows)
            r -= self._shift[:, None]
            out[start:stop] = r.mean(axis=0)
        return out
