"""Activity panel: every engine job with its state, progress, message, elapsed time and a cancel
(*Jobs*), and the open session's processing graph with run / re-run (*Pipeline*,
:mod:`studio.gui.pipeline_view`).

Slots run on the GUI thread (signals arrive through :mod:`studio.gui.bridge`).
"""

from __future__ import annotations

from PySide6.QtCore import Qt
from PySide6.QtWidgets import (QHBoxLayout, QLabel, QProgressBar, QPushButton, QScrollArea, QTabWidget,
                               QVBoxLayout, QWidget)

from studio.gui.bridge import JobBridge, show_progress


class JobRow(QWidget):
    """One job: name, progress bar with message, state, cancel button."""

    def __init__(self, bridge: JobBridge, parent: QWidget | None = None):
        super().__init__(parent)
        self.bridge = bridge
        job = bridge.job
        self.name = QLabel(job.name)
        self.name.setMinimumWidth(160)
        self.bar = QProgressBar()
        self.bar.setRange(0, 1000)
        self.bar.setFormat("%p%")
        self.message = QLabel("")
        self.message.setMinimumWidth(220)
        self.state = QLabel(job.state.value)
        self.cancel_button = QPushButton("Cancel")
        self.cancel_button.setToolTip("Stop this job at its next safe point")
        self.cancel_button.clicked.connect(self._cancel)
        lay = QHBoxLayout(self)
        lay.setContentsMargins(4, 1, 4, 1)
        for w in (self.name, self.bar, self.message, self.state, self.cancel_button):
            lay.addWidget(w)
        bridge.progressed.connect(self._on_progress)
        bridge.state_changed.connect(self._on_state)
        bridge.failed.connect(self._on_failed)

    def _cancel(self) -> None:
        self.bridge.job.cancel()
        self.cancel_button.setEnabled(False)
        self.state.setText("cancelling…")

    def _on_progress(self, fraction: float, message: str) -> None:
        show_progress(self.bar, int(fraction * 1000))
        if self.message.text() != message:
            self.message.setText(message)

    def _on_state(self, state: str) -> None:
        self.state.setText(state)
        if state in ("done", "failed", "cancelled"):
            self.cancel_button.setEnabled(False)
            if state == "done":
                self.bar.setValue(1000)
                self.message.setText(f"finished in {self.bridge.job.elapsed:.2f} s")

    def _on_failed(self, message: str, _traceback: str) -> None:
        self.message.setText(message)
        self.message.setToolTip(_traceback)
        self.state.setStyleSheet("color: #d33;")


class ActivityPanel(QWidget):
    """Lists jobs newest first; finished ones stay (capped) so users can read what happened."""

    MAX_ROWS = 50

    def __init__(self, window):
        super().__init__()
        self.rows: list[JobRow] = []
        inner = QWidget()
        self._list = QVBoxLayout(inner)
        self._list.setAlignment(Qt.AlignmentFlag.AlignTop)
        self._empty = QLabel("No jobs yet. Work started from any panel shows up here.")
        self._list.addWidget(self._empty)
        scroll = QScrollArea()
        scroll.setWidgetResizable(True)
        scroll.setWidget(inner)
        from studio.gui.pipeline_view import PipelineView

        self.pipeline = PipelineView(window)
        self.tabs = QTabWidget()
        self.tabs.addTab(scroll, "Jobs")
        self.tabs.addTab(self.pipeline, "Pipeline")
        lay = QVBoxLayout(self)
        lay.setContentsMargins(0, 0, 0, 0)
        lay.addWidget(self.tabs)
        window.engine_bridge.job_added.connect(self.add_job)

    def open_session(self, path) -> None:
        """The session's processing graph in the *Pipeline* tab."""
        self.pipeline.open_session(path)

    def busy_reason(self) -> str:
        return self.pipeline.busy_reason()

    def sizeHint(self):  # noqa: N802 (Qt API): a strip under the work area, a few rows high
        from PySide6.QtCore import QSize

        return QSize(800, 110)

    def add_job(self, bridge: JobBridge) -> None:
        self._empty.hide()
        row = JobRow(bridge)
        self.rows.insert(0, row)
        self._list.insertWidget(0, row)
        while len(self.rows) > self.MAX_ROWS:
            old = self.rows.pop()
            old.setParent(None)
            old.deleteLater()
