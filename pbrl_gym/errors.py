"""Exception hierarchy of pbrl-gym.

Every error raised for bad user input derives from :class:`PbRLError` *and* from the built-in
exception it resembles, so ``except ValueError`` keeps working for callers that do not know
about pbrl-gym.
"""

from __future__ import annotations

__all__ = [
    "PbRLError",
    "SpaceError",
    "QueryError",
    "FeedbackError",
    "StoreError",
    "ConfigError",
    "SuiteNotInstalledError",
    "UnknownEnvError",
    "ClusterError",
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


class ConfigError(PbRLError, ValueError):
    """An invalid configuration value."""


class SuiteNotInstalledError(PbRLError, ImportError):
    """An environment suite whose optional dependency is not installed."""


class UnknownEnvError(PbRLError, ValueError):
    """An environment id that no adapter knows."""


class ClusterError(PbRLError, ConnectionError):
    """A Ray cluster that a sweep cannot connect to."""
