"""Jobs that run off the caller's thread, with progress, cooperative cancel and error reporting.

A job is a plain function ``fn(ctx, *args, **kwargs)``; ``ctx`` is a :class:`JobContext` through
which the function reports progress and checks for cancellation. The :class:`Engine` runs jobs on a
pool of worker threads (numpy, numba and OpenCV release the GIL in their kernels, so threads give
real parallelism for our work while keeping results in-process without pickling).

Threads: every :class:`Job` signal (``progressed``, ``finished``, ``failed``, ``cancelled``,
``state_changed``) is emitted **on the worker thread** that runs the job. Subscribers that touch a
GUI must hop threads themselves; ``studio.gui.bridge`` does that with queued Qt signals. The CLI's
progress bar (``studio.cli.progress``) is thread-safe and subscribes directly.

This module imports no Qt.
"""

from __future__ import annotations

import enum
import itertools
import threading
import time
import traceback
from concurrent.futures import ThreadPoolExecutor
from typing import Any, Callable

from psygnal import Signal

__all__ = ["Cancelled", "JobState", "JobContext", "Job", "Engine", "run_inline"]


class Cancelled(Exception):
    """Raised inside a job by :meth:`JobContext.check_cancel` once cancel was requested."""


class JobState(str, enum.Enum):
    PENDING = "pending"
    RUNNING = "running"
    DONE = "done"
    FAILED = "failed"
    CANCELLED = "cancelled"

    @property
    def finished(self) -> bool:
        return self in (JobState.DONE, JobState.FAILED, JobState.CANCELLED)


class JobContext:
    """What a running job sees: progress reporting and the cancel flag.

    ``progress`` may be called as often as the job likes; emissions are throttled to at most one
    every ``min_interval`` seconds (plus the final 1.0) so a tight loop cannot flood the GUI.
    """

    def __init__(self, job: "Job", min_interval: float = 0.05):
        self._job = job
        self._min_interval = min_interval
        self._last_emit = 0.0

    @property
    def cancel_requested(self) -> bool:
        return self._job._cancel_event.is_set()

    def check_cancel(self) -> None:
        """Raise :class:`Cancelled` if cancel was requested. Call between chunks of work."""
        if self._job._cancel_event.is_set():
            raise Cancelled(f"job {self._job.name!r} cancelled")

    def progress(self, fraction: float, message: str = "") -> None:
        """Report progress ``fraction`` in [0, 1] with a short human message; also checks cancel."""
        fraction = float(min(max(fraction, 0.0), 1.0))
        self._job.fraction = fraction
        if message:
            self._job.message = message
        now = time.monotonic()
        if fraction >= 1.0 or now - self._last_emit >= self._min_interval:
            self._last_emit = now
            self._job.progressed.emit(fraction, self._job.message)
        self.check_cancel()

    def subrange(self, start: float, stop: float) -> "SubProgress":
        """A view of this context mapping [0, 1] onto [start, stop] of the parent's progress."""
        return SubProgress(self, start, stop)


class SubProgress:
    """Progress over a slice of a parent job's range (for jobs made of several stages)."""

    def __init__(self, parent: JobContext | "SubProgress", start: float, stop: float):
        self._parent, self._start, self._stop = parent, start, stop

    @property
    def cancel_requested(self) -> bool:
        return self._parent.cancel_requested

    def check_cancel(self) -> None:
        self._parent.check_cancel()

    def progress(self, fraction: float, message: str = "") -> None:
        f = min(max(fraction, 0.0), 1.0)
        self._parent.progress(self._start + (self._stop - self._start) * f, message)

    def subrange(self, start: float, stop: float) -> "SubProgress":
        return SubProgress(self, start, stop)


_ids = itertools.count(1)


class Job:
    """Handle on one submitted job. Signals fire on the worker thread (see module docstring)."""

    progressed = Signal(float, str)
    state_changed = Signal(str)
    finished = Signal(object)
    failed = Signal(str, str)  # (message, formatted traceback)
    cancelled = Signal()

    def __init__(self, name: str, fn: Callable[..., Any], args: tuple, kwargs: dict):
        self.id = next(_ids)
        self.name = name
        self.fraction = 0.0
        self.message = ""
        self.state = JobState.PENDING
        self.error: BaseException | None = None
        self.error_traceback = ""
        self._fn, self._args, self._kwargs = fn, args, kwargs
        self._cancel_event = threading.Event()
        self._done_event = threading.Event()
        self._result: Any = None
        self.started_at: float | None = None
        self.ended_at: float | None = None

    # -- control -------------------------------------------------------------------------------
    def cancel(self) -> None:
        """Ask the job to stop at its next ``check_cancel``/``progress``; a pending job never runs."""
        self._cancel_event.set()

    def wait(self, timeout: float | None = None) -> bool:
        """Block until the job ended (any state); returns False on timeout."""
        return self._done_event.wait(timeout)

    def result(self, timeout: float | None = None) -> Any:
        """The job's return value; re-raises its exception, or :class:`Cancelled`."""
        if not self._done_event.wait(timeout):
            raise TimeoutError(f"job {self.name!r} still running after {timeout} s")
        if self.state is JobState.CANCELLED:
            raise Cancelled(f"job {self.name!r} was cancelled")
        if self.state is JobState.FAILED:
            assert self.error is not None
            raise self.error
        return self._result

    @property
    def elapsed(self) -> float:
        if self.started_at is None:
            return 0.0
        return (self.ended_at or time.monotonic()) - self.started_at

    # -- execution (worker thread) -------------------------------------------------------------
    def _set_state(self, state: JobState) -> None:
        self.state = state
        self.state_changed.emit(state.value)

    def _run(self) -> None:
        try:
            if self._cancel_event.is_set():
                self._set_state(JobState.CANCELLED)
                self.cancelled.emit()
                return
            self.started_at = time.monotonic()
            self._set_state(JobState.RUNNING)
            ctx = JobContext(self)
            try:
                result = self._fn(ctx, *self._args, **self._kwargs)
            except Cancelled:
                self.ended_at = time.monotonic()
                self._set_state(JobState.CANCELLED)
                self.cancelled.emit()
                return
            except Exception as exc:  # reported, never swallowed silently
                self.ended_at = time.monotonic()
                self.error = exc
                self.error_traceback = traceback.format_exc()
                self._set_state(JobState.FAILED)
                self.failed.emit(f"{type(exc).__name__}: {exc}", self.error_traceback)
                return
            self.ended_at = time.monotonic()
            self._result = result
            self.fraction = 1.0
            self._set_state(JobState.DONE)
            self.finished.emit(result)
        finally:
            self._done_event.set()


class Engine:
    """A pool of worker threads that runs :class:`Job` s.

    ``job_added`` fires on the submitting thread with the new job, so an activity view can list it
    before it starts. ``shutdown`` cancels what is pending/running and waits for the workers.
    """

    job_added = Signal(object)

    def __init__(self, max_workers: int = 2):
        self._pool = ThreadPoolExecutor(max_workers=max_workers, thread_name_prefix="studio-engine")
        self._jobs: list[Job] = []
        self._lock = threading.Lock()
        # start the workers now: the pool would start each on a first submit, and starting a
        # thread waits for the OS to run it — a GUI thread submitting a job on a loaded machine
        # waited 1.8 s for that once (heartbeat)
        ready = threading.Barrier(max_workers + 1)
        for _ in range(max_workers):
            self._pool.submit(ready.wait, 10)
        ready.wait(10)

    def create(self, fn: Callable[..., Any], *args: Any, name: str | None = None, **kwargs: Any) -> Job:
        """Make a :class:`Job` for ``fn(ctx, *args, **kwargs)`` without starting it.

        Lets a caller connect to the job's signals before anything can fire; then :meth:`start`.
        """
        return Job(name or getattr(fn, "__name__", "job"), fn, args, kwargs)

    def start(self, job: Job) -> Job:
        """Queue a job made by :meth:`create` on the worker pool."""
        with self._lock:
            self._jobs.append(job)
        self.job_added.emit(job)
        job._future = self._pool.submit(job._run)  # kept reachable for debugging
        return job

    def submit(self, fn: Callable[..., Any], *args: Any, name: str | None = None, **kwargs: Any) -> Job:
        """Run ``fn(ctx, *args, **kwargs)`` on a worker thread; returns its :class:`Job` at once."""
        return self.start(self.create(fn, *args, name=name, **kwargs))

    @property
    def jobs(self) -> list[Job]:
        with self._lock:
            return list(self._jobs)

    def active_jobs(self) -> list[Job]:
        return [j for j in self.jobs if not j.state.finished]

    def shutdown(self, cancel: bool = True, timeout: float | None = 10.0) -> None:
        """Cancel (optionally) and wait up to ``timeout`` s for every job to end."""
        if cancel:
            for job in self.jobs:
                job.cancel()
        deadline = None if timeout is None else time.monotonic() + timeout
        for job in self.jobs:
            remaining = None if deadline is None else max(0.0, deadline - time.monotonic())
            job.wait(remaining)
        self._pool.shutdown(wait=False, cancel_futures=True)


def run_inline(fn: Callable[..., Any], *args: Any, name: str | None = None, **kwargs: Any) -> Job:
    """Run a job function synchronously on the calling thread (tests, scripts); returns the Job."""
    job = Job(name or getattr(fn, "__name__", "job"), fn, args, kwargs)
    job._run()
    return job
