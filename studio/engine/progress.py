"""The one progress/cancel contract of every step, and the contexts that implement it.

A step is ``fn(ctx, ...)``; ``ctx`` is a :class:`Progress`: ``progress(fraction, message)`` reports
(and raises :class:`~studio.engine.jobs.Cancelled` once cancel was asked), ``check_cancel()`` only
checks, ``cancel_requested`` reads the flag, ``subrange(a, b)`` maps a sub-stage's [0, 1] onto
[a, b] of the parent. Implementations:

- :class:`~studio.engine.jobs.JobContext` — a job run by the :class:`~studio.engine.Engine`;
- :class:`NullProgress` — a step called directly (scripts, tests): reports nowhere, never cancels;
- :class:`CancelOnly` — a step's helper threads: honour the parent's cancel, report nothing (the
  parent reports each finished piece, so its bar only moves forward).

:func:`as_progress` turns ``None`` into a :class:`NullProgress`, so a step never tests for ``None``.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

__all__ = ["Progress", "NullProgress", "CancelOnly", "as_progress"]


@runtime_checkable
class Progress(Protocol):
    @property
    def cancel_requested(self) -> bool: ...

    def check_cancel(self) -> None: ...

    def progress(self, fraction: float, message: str = "") -> None: ...

    def subrange(self, start: float, stop: float) -> "Progress": ...


class NullProgress:
    """A context that reports nowhere and is never cancelled."""

    cancel_requested = False

    def check_cancel(self) -> None:
        pass

    def progress(self, fraction: float, message: str = "") -> None:
        pass

    def subrange(self, start: float, stop: float) -> "NullProgress":
        return self


class CancelOnly:
    """Passes the parent's cancel through; drops progress (for helper threads of one step)."""

    def __init__(self, parent: Progress | None):
        self._parent = as_progress(parent)

    @property
    def cancel_requested(self) -> bool:
        return self._parent.cancel_requested

    def check_cancel(self) -> None:
        self._parent.check_cancel()

    def progress(self, fraction: float, message: str = "") -> None:
        self._parent.check_cancel()

    def subrange(self, start: float, stop: float) -> "CancelOnly":
        return self


def as_progress(ctx: Progress | None) -> Progress:
    """``ctx`` itself, or a :class:`NullProgress` for ``None``."""
    return NullProgress() if ctx is None else ctx
