"""The preference API shared by :class:`PreferenceEnv` and :class:`PreferenceVectorEnv`."""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import Any

import torch

from pbrl_gym._files import save_atomic
from pbrl_gym.config import PreferenceConfig
from pbrl_gym.errors import StoreError
from pbrl_gym.pairs import PairBatch
from pbrl_gym.reward_model import RewardModel
from pbrl_gym.session import PreferenceSession, RewardCallback

__all__ = ["PreferenceAPI", "find_preference_env"]


class PreferenceAPI:
    """Delegates the query/teacher/reward-model API to ``self.session``."""

    session: PreferenceSession

    @property
    def config(self) -> PreferenceConfig:
        """The preference settings in use."""
        return self.session.config

    @property
    def reward_model(self) -> RewardModel:
        """The learned reward (:class:`~pbrl_gym.reward_model.RewardModel`)."""
        return self.session.reward_model

    @property
    def num_feedback(self) -> int:
        """Number of stored (non-skipped) labels, restored ones included."""
        return self.session.num_feedback

    @property
    def num_queries(self) -> int:
        """Number of pairs asked of the teacher (skipped ones included)."""
        return self.session.num_queries

    @property
    def max_feedback(self) -> int:
        """Label budget of the automatic mode and :meth:`request_feedback`."""
        return self.session.max_feedback

    @property
    def segment_length(self) -> int:
        """Steps per segment."""
        return self.session.segment_length

    def query(self, n: int, sampler: str | None = None) -> PairBatch:
        """Draw ``n`` pairs of recorded segments.

        Args:
            n: Number of pairs.
            sampler: ``"uniform"``, ``"disagreement"``, ``"entropy"``, ``"mixed"`` or
                ``"recent"`` (see :mod:`pbrl_gym.sampling`); default: the wrapper's.

        Raises:
            QueryError: Before the buffer holds a complete segment.
        """
        return self.session.query(n, sampler)

    def give_feedback(
        self, batch: PairBatch, labels: Any, teacher: str | Sequence[str] = "user"
    ) -> int:
        """Store labels for a query batch.

        Args:
            batch: What :meth:`query` returned.
            labels: ``(n,)`` probability that segment 1 is preferred: 0.0, 1.0, 0.5, or NaN
                to skip (not stored).
            teacher: Name stored with each label, or one name per pair.

        Returns:
            The number of labels stored.

        Raises:
            FeedbackError: (a ``ValueError``) on a length mismatch, an unsupported value,
                segments of another length or feature size, or pairs given feedback before.
            FeedbackNotSavedError: (a ``StoreError``) The store could not be written; nothing
                was recorded, and the labels ride on the error to be given again.
        """
        return self.session.give_feedback(batch, labels, teacher)

    def train_reward(self) -> dict[str, float]:
        """Train the reward ensemble on all stored pairs with the PMR loss (Eq. (5)-(6)).

        Returns:
            At least ``loss`` and ``accuracy`` (training accuracy on decided labels).
        """
        return self.session.train_reward()

    def request_feedback(
        self, n: int | None = None, sampler: str | None = None
    ) -> dict[str, float] | None:
        """Run one feedback round with the wrapper's teacher (query, label, train, callbacks).

        Args:
            n: Pairs to ask (None: ``queries_per_feedback``), fewer when the label budget or
                the recorded segments run short (``k`` complete segments make at most
                ``k * (k - 1) / 2`` distinct pairs).
            sampler: As for :meth:`query` (None: the configured one).

        Returns:
            The reward model's training info, or None when the budget is spent, fewer than two
            complete segments are recorded, or the round stored no label and none was stored
            before (otherwise the model retrains on the stored pairs).

        Raises:
            FeedbackNotSavedError: (a ``StoreError``) The store could not be written; nothing
                of the round was recorded (no label, no budget spent), and the teacher's labels
                ride on the error: ``give_feedback(err.batch, err.labels, err.teachers)``.
        """
        return self.session.request_feedback(n, sampler)

    def on_reward_update(self, callback: RewardCallback) -> None:
        """Register ``callback(info: dict[str, float])``, called after every reward update."""
        self.session.on_reward_update(callback)

    def preference_data(self) -> PairBatch:
        """All stored labelled pairs."""
        return self.session.pairs()

    def state_dict(self) -> dict[str, Any]:
        """Everything needed to resume: reward model, pairs, recorded segments, counters, RNG
        states (the env's and its teacher's).

        Like ``torch.nn.Module.state_dict``, it holds references to the live tensors and
        arrays, not copies: training after the call changes it. Write it (:meth:`save`) or
        ``copy.deepcopy`` it to keep a snapshot."""
        return self.session.state_dict()

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore what :meth:`state_dict` returned (recorded segments only from an env with
        the same number of sub-envs and buffer size). A wrapper with a store keeps the stored
        labels the state lacks (committed after it was saved), and its ``num_queries`` is at
        least the store's count.

        Raises:
            StoreError: A state saved from an env with other spaces, segment length or reward
                ensemble.
        """
        self.session.load_state_dict(state)
        after_load = getattr(self.session.teacher, "after_load", None)
        if callable(after_load):  # e.g. the web teacher: no states to replay of older steps
            after_load()

    def save(self, path: str | os.PathLike[str]) -> None:
        """Write :meth:`state_dict` (the trained reward model, the labelled pairs, the recorded
        segments) to ``path`` with ``torch.save``, through a temporary file flushed to disk
        (``fsync``) before it replaces ``path``, so neither a crash nor a power loss leaves
        half a file."""
        folder = os.path.dirname(os.path.abspath(path))
        if not os.path.isdir(folder):
            raise FileNotFoundError(
                f"save({os.fspath(path)!r}): no folder {folder!r}; create it first"
            )
        save_atomic(self.state_dict(), path)

    def load(self, path: str | os.PathLike[str]) -> None:
        """Restore a file written by :meth:`save` into this env.

        The file holds NumPy arrays besides tensors, so it is read with
        ``torch.load(weights_only=False)``, which can run code from the file: load only files
        you trust (your own).

        Raises:
            FileNotFoundError: If ``path`` does not exist.
            StoreError: A file that is not one :meth:`save` wrote, or one saved from an env with
                other spaces, segment length or reward ensemble.
        """
        try:
            state = torch.load(path, weights_only=False)
        except FileNotFoundError:
            raise
        except Exception as exc:  # noqa: BLE001 - any unreadable file
            raise StoreError(
                f"load({os.fspath(path)!r}): expected a file written by save(); it cannot be "
                f"read ({type(exc).__name__}: {exc})"
            ) from None
        self.load_state_dict(state)


def find_preference_env(env: Any) -> PreferenceAPI | None:
    """The preference wrapper inside ``env``, or None.

    Looks through a Gymnasium wrapper chain (``.env``), a Gymnasium vector env and the sub-envs
    and wrappers of a Stable-Baselines3 ``VecEnv`` (``.envs``, ``.venv``).

    Example:
        >>> import gymnasium as gym
        >>> from pbrl_gym import PreferenceEnv, find_preference_env
        >>> env = gym.wrappers.RecordEpisodeStatistics(PreferenceEnv(gym.make("Pendulum-v1")))
        >>> type(find_preference_env(env)).__name__
        'PreferenceEnv'
    """
    for candidate in list(getattr(env, "envs", None) or [env]):
        e = candidate
        while e is not None:
            if isinstance(e, PreferenceAPI):
                return e
            e = getattr(e, "env", None)
    venv = getattr(env, "venv", None)
    return find_preference_env(venv) if venv is not None else None
