"""Ctrl-C that stops a training run between two env steps, where its state is whole.

A ``KeyboardInterrupt`` raised wherever Python happens to be (inside a feedback round, between
the critic's and the actor's update, between storing a transition and counting it) leaves a
checkpoint saved from there describing a run that never existed: a resumed run would ask a
round's labels twice or repeat a step. Inside :class:`DeferredInterrupt`, the first SIGINT only
records the request; the agents' training loops call :func:`stop_point` at the top of each
step, which raises :class:`StopRequested` there. A second SIGINT raises ``KeyboardInterrupt`` at
once (the state may then be half-updated, and nothing should be saved from it).

Outside the context manager (an agent trained from Python without it), :func:`stop_point` does
nothing and SIGINT behaves as Python's default.
"""

from __future__ import annotations

import signal
import sys
import threading
from types import FrameType, TracebackType

__all__ = ["DeferredInterrupt", "StopRequested", "stop_point", "stop_requested"]


class StopRequested(KeyboardInterrupt):
    """Raised by :func:`stop_point` after a deferred Ctrl-C: the run stopped between two env
    steps, so a checkpoint saved now resumes it exactly."""


_active: list[DeferredInterrupt] = []  # the innermost context manager is the last


class DeferredInterrupt:
    """Context manager: the first SIGINT inside it asks the run to stop at the next step
    boundary; the second stops it at once.

    Args:
        message: Printed to stderr on the first SIGINT.

    Installs its handler only in the main thread (the only one that receives signals) and
    restores the previous handler on exit.
    """

    def __init__(self, message: str = "") -> None:
        self.message = message or (
            "stopping after the current step (a feedback round or an evaluation in progress "
            "finishes first); press Ctrl-C again to stop at once without saving"
        )
        self.requested = False
        self._previous: object = None
        self._installed = False

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        if self.requested:
            raise KeyboardInterrupt
        self.requested = True
        print(f"\n{self.message}", file=sys.stderr, flush=True)

    def check(self) -> None:
        """Raise :class:`StopRequested` if a stop was asked for."""
        if self.requested:
            raise StopRequested

    def __enter__(self) -> DeferredInterrupt:
        if threading.current_thread() is threading.main_thread():
            self._previous = signal.signal(signal.SIGINT, self._handle)
            self._installed = True
        _active.append(self)
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        _active.remove(self)
        if self._installed:
            signal.signal(signal.SIGINT, self._previous)  # type: ignore[arg-type]
            self._installed = False


def stop_point() -> None:
    """Where a training loop may stop: raises :class:`StopRequested` if a
    :class:`DeferredInterrupt` in effect has received SIGINT, else returns at once."""
    if _active and _active[-1].requested:
        raise StopRequested


def stop_requested() -> bool:
    """Whether a :class:`DeferredInterrupt` in effect has received SIGINT (for loops that wait,
    such as a feedback round waiting for people, to end their wait early)."""
    return bool(_active) and _active[-1].requested
