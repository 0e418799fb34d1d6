"""Bridge engine job signals (emitted on worker threads) into Qt signals on the GUI thread.

psygnal callbacks run on the worker thread; emitting a Qt signal from there to a QObject living in
the GUI thread is delivered as a *queued* connection, so every slot connected to a
:class:`JobBridge` runs on the GUI thread and may touch widgets.
"""

from __future__ import annotations

from PySide6.QtCore import QObject, Signal

from studio.engine import Engine, Job


class JobBridge(QObject):
    """Qt-side mirror of one :class:`~studio.engine.Job`. Slots run on the GUI thread."""

    progressed = Signal(float, str)
    state_changed = Signal(str)
    finished = Signal(object)
    failed = Signal(str, str)
    cancelled = Signal()

    def __init__(self, job: Job, parent: QObject | None = None):
        super().__init__(parent)
        self.job = job
        # Direct psygnal connections: called on the worker thread, re-emitted as Qt signals.
        job.progressed.connect(self.progressed.emit)
        job.state_changed.connect(self.state_changed.emit)
        job.finished.connect(self.finished.emit)
        job.failed.connect(self.failed.emit)
        job.cancelled.connect(self.cancelled.emit)


class EngineBridge(QObject):
    """Wraps an :class:`Engine` for the GUI: ``job_added`` carries a :class:`JobBridge`."""

    job_added = Signal(object)

    def __init__(self, engine: Engine, parent: QObject | None = None):
        super().__init__(parent)
        self.engine = engine
        self._bridges: dict[int, JobBridge] = {}

    def create(self, fn, *args, name: str | None = None, **kwargs) -> JobBridge:
        """A bridge for ``fn(ctx, ...)`` whose job has not started: connect its signals, then
        :meth:`start` it. (A job can end before ``submit`` returns; slots connected after that
        would never hear of it.)"""
        job = self.engine.create(fn, *args, name=name, **kwargs)
        bridge = JobBridge(job, self)
        self._bridges[job.id] = bridge
        return bridge

    def start(self, bridge: JobBridge) -> JobBridge:
        self.job_added.emit(bridge)
        self.engine.start(bridge.job)
        return bridge

    def submit(self, fn, *args, name: str | None = None, **kwargs) -> JobBridge:
        """Create and start at once, for callers that only watch through ``job_added``."""
        return self.start(self.create(fn, *args, name=name, **kwargs))
