"""Exception hierarchy of pbrl-gym.

Every error raised for bad user input derives from :class:`PbRLError` *and* from the built-in
exception it resembles, so ``except ValueError`` keeps working for callers that do not know
about pbrl-gym.
"""

from __future__ import annotations

from typing import Any

__all__ = [
    "PbRLError",
    "SpaceError",
    "QueryError",
    "FeedbackError",
    "StoreError",
    "FeedbackNotSavedError",
    "ConfigError",
    "SuiteNotInstalledError",
    "UnknownEnvError",
    "ClusterError",
    "NonFiniteError",
]


class PbRLError(Exception):
    """Base class of every error raised by pbrl-gym."""


class SpaceError(PbRLError, ValueError):
    """An observation or action space the component cannot handle."""


class QueryError(PbRLError, RuntimeError):
    """A preference query that cannot be answered yet (e.g. not enough recorded steps)."""


class FeedbackError(PbRLError, ValueError):
    """Labels that do not match their query batch or hold an unsupported value."""


class StoreError(PbRLError, ValueError):
    """A preference store that does not fit the environment it is opened with."""


class FeedbackNotSavedError(StoreError):
    """Labels that could not be committed to the preference store.

    Nothing of them was recorded (no label stored, no budget spent); they ride on the error, to
    be given again once the store can be written:
    ``env.give_feedback(err.batch, err.labels, err.teachers)``.

    Attributes:
        batch: The query batch (a :class:`~pbrl_gym.PairBatch`) the labels are for.
        labels: ``(n,)`` the labels, one per pair of ``batch``.
        teachers: The teacher's name, or one name per pair.
    """

    def __init__(
        self, message: str, batch: Any = None, labels: Any = None, teachers: Any = None
    ) -> None:
        super().__init__(message)
        self.batch = batch
        self.labels = labels
        self.teachers = teachers


class ConfigError(PbRLError, ValueError):
    """An invalid configuration value."""


class SuiteNotInstalledError(PbRLError, ImportError):
    """An environment suite whose optional dependency is not installed."""


class UnknownEnvError(PbRLError, ValueError):
    """An environment id that no adapter knows."""


class ClusterError(PbRLError, ConnectionError):
    """A Ray cluster that a sweep cannot connect to."""


class NonFiniteError(PbRLError, FloatingPointError):
    """A loss or gradient holding NaN or inf, refused before it reaches the weights."""
