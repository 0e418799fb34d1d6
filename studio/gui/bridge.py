"""Bridge engine job signals (emitted on worker threads) into Qt signals on the GUI thread.

psygnal callbacks run on the worker thread; emitting a Qt signal from there to a QObject living in
the GUI thread is delivered as a *queued* connection, so every slot connected to a
:class:`JobBridge` runs on the GUI thread and may touch widgets.
"""

from __future__ import annotations

from PySide6.QtCore import QObject, QTimer, Signal

from studio.engine import Engine, Job

#: a job's progress reaches the widgets at most this often (the first at once, the latest after):
#: a QProgressBar repaints itself synchronously on every new value (10-20 ms of GUI thread each
#: under Xvfb, the stall profiler found: the inspector's bar and the activity panel's, per event)
PROGRESS_MS = 100


def show_progress(bar, value: int, text: str | None = None) -> None:
    """Set a QProgressBar's value (and format) to be painted with the window's next paint.
    ``QProgressBar.setValue`` repaints at once, synchronously, whenever the shown text or bar
    moves (7-20 ms of GUI thread per call under Xvfb, and again for the format): with updates
    off meanwhile, the change is one ordinary, coalesced update instead."""
    if bar.value() == value and (text is None or bar.format() == text):
        return
    bar.setUpdatesEnabled(False)
    try:
        bar.setValue(value)
        if text is not None:
            bar.setFormat(text)
    finally:
        bar.setUpdatesEnabled(True)   # schedules the update


class JobBridge(QObject):
    """Qt-side mirror of one :class:`~studio.engine.Job`. Slots run on the GUI thread."""

    progressed = Signal(float, str)     # throttled to one per PROGRESS_MS (the latest kept)
    state_changed = Signal(str)
    finished = Signal(object)
    failed = Signal(str, str)
    cancelled = Signal()
    _progress_in = Signal(float, str)   # every report, on the GUI thread

    def __init__(self, job: Job, parent: QObject | None = None):
        super().__init__(parent)
        self.job = job
        self._latest: tuple[float, str] | None = None
        self._throttle = QTimer(self)
        self._throttle.setSingleShot(True)
        self._throttle.setInterval(PROGRESS_MS)
        self._throttle.timeout.connect(self._flush)
        self._progress_in.connect(self._on_progress)
        for end in (self.finished, self.failed, self.cancelled):   # connected first: runs before
            end.connect(self._drop)                                # any slot of a panel
        # Direct psygnal connections: called on the worker thread, re-emitted as Qt signals.
        job.progressed.connect(self._progress_in.emit)
        job.state_changed.connect(self.state_changed.emit)
        job.finished.connect(self.finished.emit)
        job.failed.connect(self.failed.emit)
        job.cancelled.connect(self.cancelled.emit)

    def _on_progress(self, fraction: float, message: str) -> None:
        if self._throttle.isActive():
            self._latest = (fraction, message)
            return
        self.progressed.emit(fraction, message)
        self._throttle.start()

    def _flush(self) -> None:
        if self._latest is not None:
            latest, self._latest = self._latest, None
            self.progressed.emit(*latest)
            self._throttle.start()

    def _drop(self, *_args) -> None:
        """The job ended: a progress report still held back would show after its result."""
        self._throttle.stop()
        self._latest = None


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
