"""The activity panel's *Pipeline* tab: the open session's processing graph (issue 14 §1).

One row per step in run order — its subjects' states counted, the steps it needs — and under it
one row per subject (camera, recording, take) with its state and why (the error of a failed one,
what changed for a stale one). *Run step* runs what is missing, stale or failed of the selected
step, *Re-run step* every subject of it (``studio run --only STEP [--force]``), here or on Dask
(*run on*: a LocalCluster or a farm's TLS scheduler); the log shows what the run did. Binds :mod:`studio.app.pipeline_view`; reading the states and running are engine jobs
(with progress and cancel in the *Jobs* tab).
"""

from __future__ import annotations

from pathlib import Path

from PySide6.QtCore import Qt, Signal
from PySide6.QtGui import QBrush, QColor
from PySide6.QtWidgets import (QComboBox, QHBoxLayout, QLabel, QLineEdit, QPlainTextEdit, QPushButton, QSplitter,
                               QTreeWidget, QTreeWidgetItem, QVBoxLayout, QWidget)

from studio.app import pipeline_view
from studio.gui.calibration.style import BADGE_COLOURS

#: a state's colour: the review badges' (done = pass, stale/missing = warn, failed = fail)
STATE_COLOURS = {"done": BADGE_COLOURS["pass"], "stale": BADGE_COLOURS["warn"], "missing": "#888888",
                 "failed": BADGE_COLOURS["fail"], "empty": "#888888"}


class PipelineView(QWidget):
    """The tab. ``updated`` after the graph is shown again (a session read, a run finished)."""

    updated = Signal()

    def __init__(self, window, parent=None):
        super().__init__(parent)
        self.window = window
        self.root: Path | None = None
        self.running = None                 # the JobBridge of a run in progress
        self.steps: list[pipeline_view.StepView] = []
        self.title = QLabel("Open a session (File → Open session) to see its processing steps.")
        self.refresh_button = QPushButton("Refresh")
        self.refresh_button.setToolTip("Read every step's state again (inputs changed outside the studio)")
        self.refresh_button.clicked.connect(self.refresh)
        self.run_button = QPushButton("Run step")
        self.run_button.setToolTip("Run what is missing, stale or failed of the selected step "
                                   "(studio run --only STEP)")
        self.run_button.clicked.connect(lambda: self.run_selected(force=False))
        self.rerun_button = QPushButton("Re-run step")
        self.rerun_button.setToolTip("Run every subject of the selected step again (studio run --only STEP --force)")
        self.rerun_button.clicked.connect(lambda: self.run_selected(force=True))
        self.where = QComboBox()
        self.where.addItems(["here", "Dask: 2 local workers", "Dask farm…"])
        self.where.setToolTip("Where the step's tasks run: in this process, on a Dask LocalCluster on "
                              "127.0.0.1, or on a farm's TLS scheduler (studio run --workers / --scheduler)")
        self.scheduler = QLineEdit()
        self.scheduler.setPlaceholderText("tls://HOST:8786")
        self.scheduler.setToolTip("The farm's scheduler; certificates from the Dask config "
                                  "(distributed.comm.tls); the session on storage the workers share")
        self.scheduler.setVisible(False)
        self.where.currentIndexChanged.connect(lambda i: self.scheduler.setVisible(i == 2))
        top = QHBoxLayout()
        top.addWidget(self.title, 1)
        top.addWidget(QLabel("run on"))
        top.addWidget(self.where)
        top.addWidget(self.scheduler)
        for b in (self.refresh_button, self.run_button, self.rerun_button):
            b.setEnabled(False)
            top.addWidget(b)
        self.tree = QTreeWidget()
        self.tree.setHeaderLabels(["step", "per", "state", "detail"])
        self.tree.setUniformRowHeights(True)
        self.tree.setColumnWidth(0, 230)
        self.tree.setColumnWidth(1, 80)
        self.tree.setColumnWidth(2, 170)
        self.tree.currentItemChanged.connect(lambda *_: self._enable())
        self.log = QPlainTextEdit()
        self.log.setReadOnly(True)
        self.log.setPlaceholderText("What a run did shows here.")
        split = QSplitter(Qt.Orientation.Horizontal)
        split.addWidget(self.tree)
        split.addWidget(self.log)
        split.setSizes([700, 300])
        lay = QVBoxLayout(self)
        lay.setContentsMargins(2, 2, 2, 2)
        lay.addLayout(top)
        lay.addWidget(split, 1)

    # -- a session ---------------------------------------------------------------------------
    def open_session(self, path) -> None:
        self.root = Path(path)
        self.title.setText(f"Processing steps of <b>{self.root.name}</b> — reading…")
        self.refresh()

    def refresh(self) -> None:
        if self.root is None:
            return
        root = self.root
        bridge = self.window.engine_bridge.create(pipeline_view.overview, str(root),
                                                  name=f"read the processing state of {root.name}")
        bridge.finished.connect(lambda steps: self._show(steps) if self.root == root else None)
        bridge.failed.connect(lambda msg, _tb: self.title.setText(f"Cannot read the steps of {root.name}: {msg}"))
        self.window.engine_bridge.start(bridge)

    def selected_step(self) -> str | None:
        item = self.tree.currentItem()
        if item is None:
            return None
        while item.parent() is not None:
            item = item.parent()
        return item.data(0, Qt.ItemDataRole.UserRole)

    def select_step(self, name: str) -> None:
        for i in range(self.tree.topLevelItemCount()):
            item = self.tree.topLevelItem(i)
            if item.data(0, Qt.ItemDataRole.UserRole) == name:
                self.tree.setCurrentItem(item)
                return
        raise KeyError(f"no step {name!r} in the graph")

    # -- running -----------------------------------------------------------------------------
    def run_selected(self, force: bool = False) -> None:
        step = self.selected_step()
        if step is None or self.root is None or self.running is not None:
            return
        root = self.root
        what = "re-run" if force else "run"
        where = self.where.currentIndex()
        workers = 2 if where == 1 else None
        scheduler = (self.scheduler.text().strip() or "tls://(none given)") if where == 2 else None
        bridge = self.window.engine_bridge.create(pipeline_view.run_step, str(root), step, force,
                                                  workers=workers, scheduler=scheduler,
                                                  name=f"{what} {step} on {root.name}")
        self.running = bridge
        self._enable()
        self.log.appendPlainText(f"— {what} {step}")

        def ended(outcome=None, error: str | None = None) -> None:
            self.running = None
            if error is not None:
                self.log.appendPlainText(f"{step}: {error}")
            else:
                for line in outcome.lines:
                    self.log.appendPlainText(line)
                if self.root == root:
                    self._show(outcome.steps)
            self._enable()

        bridge.finished.connect(lambda outcome: ended(outcome))
        bridge.failed.connect(lambda msg, _tb: ended(error=f"failed: {msg}"))
        bridge.cancelled.connect(lambda: ended(error="cancelled (what finished before is kept)"))
        self.window.engine_bridge.start(bridge)

    def busy_reason(self) -> str:
        return "a processing step is running" if self.running is not None else ""

    # -- showing -----------------------------------------------------------------------------
    def _show(self, steps: list[pipeline_view.StepView]) -> None:
        chosen = self.selected_step()
        self.steps = list(steps)
        self.tree.clear()
        for v in self.steps:
            after = f" (after {', '.join(v.after)})" if v.after else ""
            item = QTreeWidgetItem([v.title, v.per, v.summary(), f"{v.name}{after}"])
            item.setData(0, Qt.ItemDataRole.UserRole, v.name)
            item.setForeground(2, QBrush(QColor(STATE_COLOURS[v.state])))
            for s in v.subjects:
                child = QTreeWidgetItem([s.subject, "", s.state, s.detail])
                child.setForeground(2, QBrush(QColor(STATE_COLOURS.get(s.state, "#888888"))))
                child.setToolTip(3, s.detail)
                item.addChild(child)
            self.tree.addTopLevelItem(item)
            item.setExpanded(v.state in ("failed", "stale"))
        todo = sum(1 for v in self.steps for s in v.subjects if s.state != "done")
        name = self.root.name if self.root else ""
        self.title.setText(f"Processing steps of <b>{name}</b>: {len(self.steps)} steps, "
                           + (f"{todo} subject(s) to run" if todo else "everything done"))
        if chosen is not None and any(v.name == chosen for v in self.steps):
            self.select_step(chosen)
        elif self.steps:
            self.tree.setCurrentItem(self.tree.topLevelItem(0))
        self._enable()
        self.updated.emit()

    def _enable(self) -> None:
        idle = self.running is None and self.root is not None
        self.refresh_button.setEnabled(idle)
        has = self.selected_step() is not None
        self.run_button.setEnabled(idle and has)
        self.rerun_button.setEnabled(idle and has)
