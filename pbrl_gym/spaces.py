"""Turn observations and actions of supported spaces into flat float32 features.

The reward model consumes one flat vector per step. Observations may be ``Box`` (flattened),
``Discrete`` (one-hot) or ``Dict``/``Tuple`` of those (flattened in the order of
:func:`gymnasium.spaces.flatten`, i.e. sorted keys for ``Dict``). Actions may be ``Box``
(flattened) or ``Discrete`` (one-hot).
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from gymnasium import spaces

from pbrl_gym.errors import SpaceError

__all__ = ["FeatureEncoder", "SpaceSignature", "check_supported", "space_signature"]

_OBS_SUPPORTED = "Box, Discrete, or a Dict/Tuple of Box and Discrete"
_ACT_SUPPORTED = "Box or Discrete"


def _obs_ok(space: spaces.Space) -> bool:
    if isinstance(space, spaces.Box | spaces.Discrete):
        return True
    if isinstance(space, spaces.Dict):  # an empty Dict or Tuple has nothing to encode
        return bool(space.spaces) and all(_obs_ok(s) for s in space.spaces.values())
    if isinstance(space, spaces.Tuple):
        return bool(space.spaces) and all(_obs_ok(s) for s in space.spaces)
    return False


def check_supported(observation_space: spaces.Space, action_space: spaces.Space, who: str) -> None:
    """Raise :class:`SpaceError` unless both spaces can be encoded.

    Args:
        observation_space: The env's observation space.
        action_space: The env's action space.
        who: Name of the caller, used in the message (e.g. ``"PreferenceEnv"``).
    """
    if not _obs_ok(observation_space):
        raise SpaceError(
            f"{who} needs an observation space of {_OBS_SUPPORTED}; got {observation_space!r}. "
            "Wrap the env with a gymnasium observation wrapper (e.g. FlattenObservation) first."
        )
    if not isinstance(action_space, spaces.Box | spaces.Discrete):
        raise SpaceError(f"{who} needs an action space of {_ACT_SUPPORTED}; got {action_space!r}.")
    if isinstance(action_space, spaces.Box) and not np.issubdtype(action_space.dtype, np.floating):
        raise SpaceError(
            f"{who} needs a floating-point Box action space; got dtype {action_space.dtype}."
        )


class SpaceSignature(str):
    """The text of :func:`space_signature`, which also carries the texts the same spaces had
    before (``repr`` of the spaces), so that stores and checkpoints written then still match.

    Example:
        >>> import gymnasium as gym
        >>> sig = space_signature(gym.spaces.Box(-1, 1, (2,)), gym.spaces.Discrete(3))
        >>> sig
        'observation_space=Box(-1.0, 1.0, (2,), float32); action_space=Discrete(3)'
        >>> sig.matches("observation_space=Box(-1.0, 1.0, (2,), float32); action_space=Discrete(3)")
        True
    """

    legacy: tuple[str, ...]
    """Older texts of the same spaces, accepted by :meth:`matches`."""

    def __new__(cls, text: str, legacy: tuple[str, ...] = ()) -> SpaceSignature:
        self = super().__new__(cls, text)
        self.legacy = tuple(dict.fromkeys(t for t in legacy if t != text))
        return self

    def matches(self, other: object) -> bool:
        """Whether ``other`` (a stored signature) describes these spaces."""
        return other == str(self) or other in self.legacy


def space_signature(observation_space: spaces.Space, action_space: spaces.Space) -> SpaceSignature:
    """A canonical text description of both spaces, used to match a store or a checkpoint to an
    env.

    It is built from each space's type, shape, dtype, ``n`` and ``start``, and its bounds written
    exactly (``repr`` of each value, or of the one value when all are equal; a hash of their
    bytes for more than 32 values), so it does not depend on NumPy's print options
    (``np.set_printoptions``). Its :attr:`~SpaceSignature.legacy` holds the ``repr(space)``
    texts that earlier versions wrote, which stores and checkpoints still accept.
    """
    both = (observation_space, action_space)
    legacy = [_describe(repr, *both)]
    with np.printoptions(**_NUMPY_PRINT_DEFAULTS):
        legacy.append(_describe(_legacy, *both))
    return SpaceSignature(_describe(_canonical, *both), tuple(legacy))


def _describe(text: Callable[[spaces.Space], str], obs: spaces.Space, act: spaces.Space) -> str:
    return f"observation_space={text(obs)}; action_space={text(act)}"


_NUMPY_PRINT_DEFAULTS: dict[str, Any] = {
    "edgeitems": 3, "threshold": 1000, "floatmode": "maxprec", "precision": 8, "suppress": False,
    "linewidth": 75, "nanstr": "nan", "infstr": "inf", "sign": "-", "formatter": None,
    "legacy": False,
}  # fmt: skip
_MOST_LISTED_BOUNDS = 32


def _canonical(space: spaces.Space) -> str:
    if isinstance(space, spaces.Box):
        return f"Box({_bound(space.low)}, {_bound(space.high)}, {space.shape}, {space.dtype})"
    if isinstance(space, spaces.Discrete):
        start = f", start={int(space.start)}" if int(space.start) != 0 else ""
        return f"Discrete({int(space.n)}{start})"
    if isinstance(space, spaces.Dict):
        return "Dict(" + ", ".join(f"{k!r}: {_canonical(s)}" for k, s in space.spaces.items()) + ")"
    if isinstance(space, spaces.Tuple):
        return "Tuple(" + ", ".join(_canonical(s) for s in space.spaces) + ")"
    return repr(space)  # unsupported spaces are refused before a signature is needed


def _bound(values: np.ndarray) -> str:
    """Exact text of a Box bound: one value when uniform, else the list, else a hash."""
    flat = np.asarray(values).reshape(-1)
    if flat.size and (flat == flat[0]).all():
        return repr(flat[0].item())
    if flat.size <= _MOST_LISTED_BOUNDS:
        return "[" + ", ".join(repr(v.item()) for v in flat) + "]"
    data = np.ascontiguousarray(values, dtype=values.dtype.newbyteorder("<")).tobytes()
    return f"sha256:{hashlib.sha256(data).hexdigest()[:16]}"


def _legacy(space: spaces.Space) -> str:
    """``repr(space)`` as Gymnasium writes it under the current print options (the signature of
    earlier versions)."""
    if isinstance(space, spaces.Box):
        return f"Box({_short(space.low)}, {_short(space.high)}, {space.shape}, {space.dtype})"
    if isinstance(space, spaces.Dict):
        return "Dict(" + ", ".join(f"{k!r}: {_legacy(s)}" for k, s in space.spaces.items()) + ")"
    if isinstance(space, spaces.Tuple):
        return "Tuple(" + ", ".join(_legacy(s) for s in space.spaces) + ")"
    return repr(space)


def _short(arr: np.ndarray) -> str:
    """Gymnasium's ``array_short_repr``."""
    if arr.size != 0 and np.min(arr) == np.max(arr):
        return str(np.min(arr))
    return str(arr)


@dataclass(frozen=True)
class FeatureEncoder:
    """Encodes batches of raw observations and actions as float32 feature matrices.

    Example:
        >>> import gymnasium as gym
        >>> enc = FeatureEncoder(gym.spaces.Discrete(3), gym.spaces.Box(-1, 1, (2,)))
        >>> enc.encode_obs(np.array([0, 2])).tolist()
        [[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]
    """

    observation_space: spaces.Space
    action_space: spaces.Space

    def __post_init__(self) -> None:
        check_supported(self.observation_space, self.action_space, "FeatureEncoder")

    @property
    def obs_dim(self) -> int:
        """Length of one observation feature vector."""
        return int(spaces.flatdim(self.observation_space))

    @property
    def act_dim(self) -> int:
        """Length of one action feature vector."""
        return int(spaces.flatdim(self.action_space))

    @property
    def unbounded(self) -> np.ndarray:
        """``(obs_dim + act_dim,)`` bool: features of ``Box`` dimensions without finite bounds.

        Bounded features (finite ``Box`` bounds, one-hot ``Discrete`` encodings) have a scale
        the space declares; unbounded ones do not, so the reward model standardises them.
        """
        return np.concatenate((_unbounded(self.observation_space), _unbounded(self.action_space)))

    def encode_obs(self, obs: Any) -> np.ndarray:
        """Encode a batch of observations.

        Args:
            obs: ``(B, *shape)`` for Box, ``(B,)`` ints for Discrete, a dict (or tuple) of such
                batches for Dict (Tuple) spaces.

        Returns:
            ``(B, obs_dim)`` float32.
        """
        return _encode(self.observation_space, obs, "observation")

    def encode_act(self, act: Any) -> np.ndarray:
        """Encode a batch of actions: ``(B, *shape)`` or ``(B,)`` -> ``(B, act_dim)`` float32."""
        return _encode(self.action_space, act, "action")

    def encode_one_obs(self, obs: Any) -> np.ndarray:
        """Encode a single observation (no batch dimension) -> ``(obs_dim,)`` float32."""
        return _encode_one(self.observation_space, obs)

    def encode_one_act(self, act: Any) -> np.ndarray:
        """Encode a single action (no batch dimension) -> ``(act_dim,)`` float32."""
        return _encode_one(self.action_space, act)


def _unbounded(space: spaces.Space) -> np.ndarray:
    """Per-feature ``True`` where a ``Box`` dimension lacks a finite low or high bound."""
    if isinstance(space, spaces.Box):
        return ~(np.isfinite(space.low) & np.isfinite(space.high)).reshape(-1)
    if isinstance(space, spaces.Discrete):
        return np.zeros(int(space.n), bool)
    subs = space.spaces.values() if isinstance(space, spaces.Dict) else space.spaces
    return np.concatenate([_unbounded(s) for s in subs])


_BYTE = 1.0 / 255.0


def _as_float32(x: Any, space: spaces.Box, what: str) -> np.ndarray:
    """``x`` as a float32 array, or a :class:`SpaceError` naming ``space`` (for strings, None,
    ragged lists: NumPy's own errors would not say which space was expected)."""
    try:
        if x is None:  # NumPy would make it NaN
            raise TypeError
        return np.asarray(x, dtype=np.float32)
    except (TypeError, ValueError):
        raise SpaceError(
            f"expected {what} for {space!r}; got {type(x).__name__} {x!r:.60}"
        ) from None


def _encode_one(space: spaces.Space, x: Any) -> np.ndarray:
    if isinstance(space, spaces.Box):
        if isinstance(x, Mapping):
            raise SpaceError(f"expected an array for {space!r}; got a dict with keys {list(x)}")
        arr = _as_float32(x, space, "numbers").reshape(-1)
        if arr.shape[0] != math.prod(space.shape):
            raise SpaceError(
                f"expected one value of shape {space.shape} for {space!r}; got "
                f"{np.shape(x)} ({arr.shape[0]} values)"
            )
        return arr * _BYTE if space.dtype == np.uint8 else arr
    if isinstance(space, spaces.Discrete):
        if not isinstance(x, int | np.integer) or isinstance(x, bool):
            arr = np.asarray(x)
            if arr.shape != () or arr.dtype.kind not in "iu":
                raise SpaceError(f"expected an integer value in {space!r}; got {x!r}")
        i = int(x) - int(space.start)
        if not 0 <= i < space.n:
            raise SpaceError(f"expected a value in {space!r}; got {x!r}")
        out = np.zeros(int(space.n), dtype=np.float32)
        out[i] = 1.0
        return out
    return _encode(space, _batch_of_one(x), "value")[0]


def _batch_of_one(x: Any) -> Any:
    if isinstance(x, dict):
        return {k: _batch_of_one(v) for k, v in x.items()}
    if isinstance(x, tuple | list):  # Tuple.contains accepts lists too
        return tuple(_batch_of_one(v) for v in x)
    return np.asarray(x)[None]


def _encode(space: spaces.Space, x: Any, what: str) -> np.ndarray:
    if isinstance(space, spaces.Box):
        arr = _as_float32(x, space, f"a batch of numeric {what}s")
        if arr.shape[1:] != space.shape:
            raise SpaceError(
                f"expected a batch of {what}s of shape (B, {', '.join(map(str, space.shape))}); "
                f"got an array of shape {arr.shape}"
            )
        arr = arr.reshape(arr.shape[0], -1)
        return arr * np.float32(_BYTE) if space.dtype == np.uint8 else arr
    if isinstance(space, spaces.Discrete):
        raw = np.asarray(x).reshape(-1)
        if raw.size and raw.dtype.kind not in "iu":
            if raw.dtype.kind != "f" or not np.array_equal(raw, np.round(raw)):
                raise SpaceError(
                    f"expected integer {what}s in {space!r}; got an array of dtype {raw.dtype}"
                )
        idx = raw.astype(np.int64) - int(space.start)
        if idx.size and (idx.min() < 0 or idx.max() >= space.n):
            raise SpaceError(
                f"expected {what}s in {space!r}; got values in [{idx.min() + space.start}, "
                f"{idx.max() + space.start}]"
            )
        out = np.zeros((idx.shape[0], int(space.n)), dtype=np.float32)
        out[np.arange(idx.shape[0]), idx] = 1.0
        return out
    if isinstance(space, spaces.Dict):
        if not isinstance(x, Mapping):
            raise SpaceError(
                f"expected a dict batch of {what}s for {space!r}; got {type(x).__name__}"
            )
        missing = [k for k in space.spaces if k not in x]
        if missing:
            raise SpaceError(
                f"expected {what}s with the keys {list(space.spaces)} of {space!r}; "
                f"{missing} missing (got {list(x)})"
            )
        return np.concatenate([_encode(s, x[k], what) for k, s in space.spaces.items()], axis=1)
    if isinstance(space, spaces.Tuple):
        if not isinstance(x, tuple | list) or len(x) != len(space.spaces):
            got = f"{len(x)} parts" if isinstance(x, tuple | list) else type(x).__name__
            raise SpaceError(
                f"expected {what}s of {len(space.spaces)} parts for {space!r}; got {got}"
            )
        return np.concatenate([_encode(s, x[i], what) for i, s in enumerate(space.spaces)], axis=1)
    raise SpaceError(f"cannot encode {what}s of {space!r}")
