"""``PairBatch``: the one type for pairs of segments, asked or labelled.

A query returns a :class:`PairBatch` whose labels are NaN; :meth:`PreferenceEnv.give_feedback`
stores a labelled copy; the store loads labelled pairs as a :class:`PairBatch`; the reward model
trains on one (:meth:`PairBatch.features` gives its input tensors).

Pair ids are random 63-bit integers (from :func:`uuid.uuid4`), so any number of wrappers and
processes can add pairs to one store without two ids colliding. A batch also names the *source*
it was drawn from (the space signature and segment length of its env, and the id of the wrapper
that made it), so a wrapper can refuse a batch made by another.

Example:
    >>> import numpy as np
    >>> from pbrl_gym.pairs import PairBatch
    >>> z = np.zeros((2, 3, 1), np.float32)
    >>> batch = PairBatch.new(z, z, np.zeros((2, 3), bool), np.zeros((2, 3), np.float32),
    ...                       z, z, np.zeros((2, 3), bool), np.ones((2, 3), np.float32))
    >>> len(batch), batch.segment_length, bool(np.isnan(batch.labels).all())
    (2, 3, True)
    >>> batch.features()[0].shape  # (n, T, obs_dim + act_dim + 1)
    (2, 3, 3)
"""

from __future__ import annotations

import dataclasses
import math
import uuid
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pbrl_gym.errors import FeedbackError

__all__ = [
    "LABELS", "PairBatch", "check_labels", "check_shapes", "check_source", "check_teachers",
    "new_pair_ids", "step_features",
]  # fmt: skip

LABELS = (0.0, 0.5, 1.0)
"""The label values: first segment preferred, indifferent, second preferred (NaN: skipped)."""


def new_pair_ids(n: int) -> np.ndarray:
    """``(n,)`` int64 ids drawn from :func:`uuid.uuid4` (63 random bits each)."""
    return np.array([uuid.uuid4().int >> 65 for _ in range(n)], dtype=np.int64)


def step_features(obs: np.ndarray, act: np.ndarray, absorbing: np.ndarray) -> np.ndarray:
    """Concatenate ``obs (..., Do)``, ``act (..., Da)`` and the absorbing flag ``(...)``.

    Absorbing steps get zero observation and action features, so all absorbing steps share one
    input and therefore one learned reward.
    """
    keep = (~absorbing.astype(bool))[..., None].astype(np.float32)
    return np.concatenate(
        [obs * keep, act * keep, absorbing[..., None].astype(np.float32)], axis=-1
    ).astype(np.float32, copy=False)


@dataclass(frozen=True)
class PairBatch:
    """``n`` pairs of segments of ``T`` steps, with their labels once given.

    Attributes:
        obs0: ``(n, T, obs_dim)`` float32 observation features of the first segments.
        act0: ``(n, T, act_dim)`` float32 action features of the first segments.
        absorbing0: ``(n, T)`` bool, padding after a terminal step in the first segments.
        true_rewards0: ``(n, T)`` float32 env rewards of the first segments (for scripted
            teachers and evaluation only; never seen by the reward model).
        obs1, act1, absorbing1, true_rewards1: The same for the second segments.
        ids: ``(n,)`` int64 pair ids (random, unique across wrappers and processes).
        segment_ids0: ``(n,)`` int64 global step index where each first segment starts.
        segment_ids1: ``(n,)`` int64 the same for the second segments.
        labels: ``(n,)`` float64 probability that segment 1 is preferred (0.0, 0.5, 1.0); NaN
            where not labelled.
        teachers: Who gave each label ("" where not labelled).
        times: ``(n,)`` float64 Unix time of each label (NaN where not labelled).
        source: What the batch was drawn from: ``"<space signature>|T=<segment length>|<wrapper
            id>"``; empty for pairs loaded from a store.
    """

    obs0: np.ndarray
    act0: np.ndarray
    absorbing0: np.ndarray
    true_rewards0: np.ndarray
    obs1: np.ndarray
    act1: np.ndarray
    absorbing1: np.ndarray
    true_rewards1: np.ndarray
    ids: np.ndarray
    segment_ids0: np.ndarray
    segment_ids1: np.ndarray
    labels: np.ndarray
    teachers: tuple[str, ...]
    times: np.ndarray
    source: str = field(default="", compare=False)

    @classmethod
    def new(
        cls,
        obs0: np.ndarray,
        act0: np.ndarray,
        absorbing0: np.ndarray,
        true_rewards0: np.ndarray,
        obs1: np.ndarray,
        act1: np.ndarray,
        absorbing1: np.ndarray,
        true_rewards1: np.ndarray,
        segment_ids0: np.ndarray | None = None,
        segment_ids1: np.ndarray | None = None,
        source: str = "",
    ) -> PairBatch:
        """An unlabelled batch with fresh ids."""
        n = int(obs0.shape[0])
        zeros = np.zeros(n, np.int64)
        return cls(
            obs0=obs0, act0=act0, absorbing0=absorbing0, true_rewards0=true_rewards0,
            obs1=obs1, act1=act1, absorbing1=absorbing1, true_rewards1=true_rewards1,
            ids=new_pair_ids(n),
            segment_ids0=zeros if segment_ids0 is None else segment_ids0,
            segment_ids1=zeros if segment_ids1 is None else segment_ids1,
            labels=np.full(n, np.nan), teachers=("",) * n, times=np.full(n, np.nan),
            source=source,
        )  # fmt: skip

    @classmethod
    def empty(cls, segment_length: int, obs_dim: int, act_dim: int) -> PairBatch:
        """A batch of no pairs with the given shapes."""
        t = segment_length
        seg = np.zeros((0, t), np.float32)
        return cls(
            obs0=np.zeros((0, t, obs_dim), np.float32), act0=np.zeros((0, t, act_dim), np.float32),
            absorbing0=np.zeros((0, t), bool), true_rewards0=seg,
            obs1=np.zeros((0, t, obs_dim), np.float32), act1=np.zeros((0, t, act_dim), np.float32),
            absorbing1=np.zeros((0, t), bool), true_rewards1=seg,
            ids=np.zeros(0, np.int64), segment_ids0=np.zeros(0, np.int64),
            segment_ids1=np.zeros(0, np.int64), labels=np.zeros(0), teachers=(),
            times=np.zeros(0),
        )  # fmt: skip

    def __len__(self) -> int:
        return int(self.ids.shape[0])

    @property
    def segment_length(self) -> int:
        """``T``."""
        return int(self.obs0.shape[1])

    def select(self, index: np.ndarray) -> PairBatch:
        """The sub-batch at ``index`` (an integer or boolean array)."""
        index = np.asarray(index)
        pos = np.arange(len(self))[index]
        values = {k: v[index] for k, v in vars(self).items() if isinstance(v, np.ndarray)}
        return dataclasses.replace(self, teachers=tuple(self.teachers[i] for i in pos), **values)

    def labelled(self, labels: np.ndarray, teacher: str | Sequence[str], time: float) -> PairBatch:
        """A copy carrying ``labels`` given by ``teacher`` (one name, or one per pair) at Unix
        time ``time``."""
        n = len(self)
        teachers = (teacher,) * n if isinstance(teacher, str) else tuple(teacher)
        if len(teachers) != n:
            raise FeedbackError(
                f"PairBatch.labelled: expected one teacher name or {n} (one per pair); got "
                f"{len(teachers)}"
            )
        return dataclasses.replace(
            self,
            labels=np.asarray(labels, np.float64).reshape(n),
            teachers=teachers,
            times=np.full(n, float(time)),
        )

    @staticmethod
    def concat(batches: list[PairBatch]) -> PairBatch:
        """All pairs of ``batches`` in order (at least one batch)."""
        if len(batches) == 1:
            return batches[0]
        first = batches[0]
        values = {
            k: np.concatenate([getattr(b, k) for b in batches])
            for k, v in vars(first).items()
            if isinstance(v, np.ndarray)
        }
        teachers = tuple(t for b in batches for t in b.teachers)
        return dataclasses.replace(first, teachers=teachers, source="", **values)

    def features(self) -> tuple[np.ndarray, np.ndarray]:
        """Reward-model inputs ``(x0, x1)``, each ``(n, T, obs_dim + act_dim + 1)`` float32
        (:func:`step_features` of each side)."""
        return (
            step_features(self.obs0, self.act0, self.absorbing0),
            step_features(self.obs1, self.act1, self.absorbing1),
        )


def check_labels(labels: Any, n: int, who: str) -> np.ndarray:
    """``labels`` as an ``(n,)`` float64 array of 0.0 / 0.5 / 1.0 / NaN, or a FeedbackError."""
    flat = np.asarray(labels, dtype=object).reshape(-1)
    if flat.shape[0] != n:
        raise FeedbackError(
            f"{who}.give_feedback got {flat.shape[0]} labels for a batch of {n} pairs; give "
            "one label per pair (NaN to skip)"
        )
    out = np.empty(n, np.float64)
    for i, v in enumerate(flat):
        ok = isinstance(v, int | float | np.integer | np.floating) and not isinstance(v, bool)
        if ok and (math.isnan(float(v)) or float(v) in LABELS):
            out[i] = float(v)
            continue
        raise FeedbackError(
            f"{who}.give_feedback: label at index {i} is {v!r}; expected 0.0 (first segment "
            "preferred), 1.0 (second), 0.5 (indifferent) or NaN (skip)"
        )
    return out


def check_source(batch: Any, source: str, who: str) -> None:
    """Raise :class:`FeedbackError` unless ``batch`` is a :class:`PairBatch` drawn by the
    wrapper whose batches carry ``source`` (see :attr:`PairBatch.source`)."""
    if not isinstance(batch, PairBatch):
        raise FeedbackError(
            f"{who}.give_feedback expects the PairBatch returned by query(); "
            f"got {type(batch).__name__}"
        )
    if batch.source != source:
        made_for = batch.source.rsplit("|", 1)[0] or "(no source)"
        mine = source.rsplit("|", 1)[0]
        why = (
            "another wrapper of the same env"
            if made_for == mine
            else f"another env or segment length ({made_for}; this one is {mine})"
        )
        raise FeedbackError(
            f"{who}.give_feedback: this batch was drawn by {why}; label batches "
            "returned by this wrapper's query()"
        )


def check_shapes(batch: PairBatch, t: int, obs_dim: int, act_dim: int, who: str) -> None:
    """Raise :class:`FeedbackError` unless ``batch``'s segments have ``t`` steps and the feature
    sizes ``obs_dim``/``act_dim`` (e.g. imported labels made for another env)."""
    n = len(batch)
    expected = {"obs0": (n, t, obs_dim), "obs1": (n, t, obs_dim), "act0": (n, t, act_dim),
                "act1": (n, t, act_dim), "absorbing0": (n, t), "absorbing1": (n, t)}  # fmt: skip
    for name, shape in expected.items():
        got = tuple(np.shape(getattr(batch, name)))
        if got != shape:
            raise FeedbackError(
                f"{who}.give_feedback: expected {name} of shape {shape} (segments of {t} steps, "
                f"{obs_dim} observation and {act_dim} action features); got {got}. The pairs "
                "were made for another env or segment length."
            )


def check_teachers(teacher: Any, n: int, who: str) -> str | tuple[str, ...]:
    """``teacher`` as one name or a tuple of ``n`` names (one per pair), or a FeedbackError."""
    if isinstance(teacher, str):
        return teacher
    if (
        not (isinstance(teacher, Sequence) and all(isinstance(t, str) for t in teacher))
        or len(teacher) != n
    ):
        raise FeedbackError(
            f"{who}.give_feedback: expected teacher to be one name (str) or {n} names, one per "
            f"pair; got {teacher!r:.80}"
        )
    return tuple(teacher)
