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

    def submit(self, fn, *args, name: str | None = None, **kwargs) -> JobBridge:
        """Submit ``fn(ctx, ...)`` to the engine; returns the job's bridge (GUI-thread signals).

        The bridge is wired before the job starts, so no signal can be missed.
        """
        job = self.engine.create(fn, *args, name=name, **kwargs)
        bridge = JobBridge(job, self)
        self._bridges[job.id] = bridge
        self.job_added.emit(bridge)
        self.engine.start(job)
        return bridge
