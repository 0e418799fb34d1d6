"""The "Geometry & sync" review panel (issue 9 §3): binds :class:`studio.app.geo_review.GeoReviewModel`.

Left: every camera, stereo pair and the strobe sync with its pass/warn/fail badge and decision,
and the review box (accept/reject with reviewer and note). Right: tabs Camera (residuals,
views, maps, parameters), Pair, Sync (timeline, clock table, assembled frame with its split
row), Rig 3-D and Thresholds. Every read, detection, diagnostic, re-solve, frame and write runs
in the engine (:mod:`studio.app.geo_review_steps`); the widgets are built and filled a part per
turn of the event loop, so the GUI thread is never held long (the heartbeat tests).
"""

from __future__ import annotations

from pathlib import Path

from PySide6.QtCore import Qt, QTimer, Signal
from PySide6.QtGui import QBrush, QColor, QKeySequence, QShortcut
from PySide6.QtWidgets import (QHBoxLayout, QLabel, QProgressBar, QPushButton, QSplitter, QTabWidget, QTreeWidget,
                               QTreeWidgetItem, QVBoxLayout, QWidget)

from studio.app import geo_review_steps   # imported with the panel, not on a session's first open
from studio.app.geo_review import SYNC_SUBJECT, GeoReviewModel
from studio.calibration.geometric.review import GEO_CHECKS
from studio.gui.calibration.camera_list import REVIEW_COLOURS
from studio.gui.calibration.style import BADGE_COLOURS

TABS = ("Camera", "Pair", "Sync", "Rig 3-D", "Thresholds")


class GeoReviewPanel(QWidget):
    """The panel. ``ready`` when a session's review is shown; ``resolved`` after a re-solve is
    shown; ``decided`` after a decision is stored; ``report_written(path)``."""

    ready = Signal()
    resolved = Signal()
    decided = Signal()
    report_written = Signal(str)
    frame_shown = Signal()
    shown = Signal()                   # a subject's views are filled

    def __init__(self, window, parent=None):
        super().__init__(parent)
        self.window = window
        self.model = GeoReviewModel()
        self.model.changed.connect(self._refresh_later)
        self.root: Path | None = None
        self.jobs: list = []
        self.subject: str | None = None
        self.built = False
        self._queue: list = []
        self._scheduled = False
        # standalone (tests, scripts) the panel is in front; in the main window it learns it
        # from panel_visible
        self._front = not hasattr(window, "docks")
        self._unread: Path | None = None
        self._refresh_pending = False
        layout = QVBoxLayout(self)
        top = QHBoxLayout()
        self.title = QLabel("Geometry and sync review — open a calibrated session (File → Open session)")
        top.addWidget(self.title, 1)
        self.progress = QProgressBar()
        self.progress.setMinimumWidth(160)   # the title beside it is long: never squeezed to nothing
        self.progress.setMaximumWidth(260)
        self.progress.setRange(0, 1000)
        self.progress.hide()
        top.addWidget(self.progress)
        self.resolve_button = QPushButton("Re-solve without excluded views")
        self.resolve_button.setToolTip("Solve the rig again without the views you excluded — Ctrl+R")
        self.resolve_button.clicked.connect(self.resolve)
        self.resolve_button.setEnabled(False)
        top.addWidget(self.resolve_button)
        self.report_button = QPushButton("Export report…")
        self.report_button.setEnabled(False)
        self.report_button.clicked.connect(self._choose_report)
        top.addWidget(self.report_button)
        layout.addLayout(top)
        self.body = QSplitter(Qt.Orientation.Horizontal)
        layout.addWidget(self.body, 1)
        self.message = QLabel("")
        self.message.setWordWrap(True)
        layout.addWidget(self.message)
        for key, slot in (("Ctrl+R", self.resolve), ("Ctrl+Shift+A", lambda: self.review_box.decide("accepted")),
                          ("Ctrl+Shift+J", lambda: self.review_box.decide("rejected"))):
            sc = QShortcut(QKeySequence(key), self)
            sc.setContext(Qt.ShortcutContext.WidgetWithChildrenShortcut)
            sc.activated.connect(slot)

    # -- building, a part per turn of the event loop -----------------------------------------------
    def _run_parts(self, parts) -> None:
        """Run callables one per turn of the event loop (after those queued before)."""
        self._queue.extend(parts)
        if not self._scheduled and self._queue:
            self._scheduled = True
            QTimer.singleShot(0, self, self._next_part)

    def _next_part(self) -> None:
        self._scheduled = False
        if not self._queue:
            return
        part = self._queue.pop(0)
        try:
            part()
        except Exception:   # noqa: BLE001 — shown, and the parts after it still run
            import sys
            import traceback

            traceback.print_exc()
            self.message.setText(f"<span style='color:{BADGE_COLOURS['fail']}'>could not show a part of the "
                                 f"review: {sys.exc_info()[1]}</span>")
        finally:
            if self._queue and not self._scheduled:
                self._scheduled = True
                QTimer.singleShot(0, self, self._next_part)

    def _build_parts(self):
        def left():
            from studio.gui.calibration.review_box import ReviewBox

            box = QWidget()
            bl = QVBoxLayout(box)
            bl.setContentsMargins(0, 0, 0, 0)
            self.tree = QTreeWidget()
            self.tree.setHeaderLabels(["subject", "badge", "review"])
            self.tree.currentItemChanged.connect(lambda item, _old: self._select(item))
            bl.addWidget(self.tree, 1)
            self.review_box = ReviewBox()
            self.review_box.decided.connect(self.decide)
            bl.addWidget(self.review_box)
            self.notes = QLabel("")
            self.notes.setWordWrap(True)
            bl.addWidget(self.notes)
            self.body.addWidget(box)
            self.tabs = QTabWidget()
            self.tabs.currentChanged.connect(self._tab_changed)
            self.body.addWidget(self.tabs)
            self.body.setSizes([300, 1000])

        def camera():
            from studio.gui.georeview.camera_view import CameraView

            self.camera_view = CameraView(deferred=True)
            self.camera_view.toggled.connect(self.toggle_views)
            self.tabs.addTab(self.camera_view, "Camera")
            self._queue[0:0] = self.camera_view.build   # its children next, one per turn

        def pair():
            from studio.gui.georeview.pair_view import PairView

            self.pair_view = PairView()
            self.tabs.addTab(self.pair_view, "Pair")

        def sync():
            from studio.gui.georeview.sync_view import SyncView

            self.sync_view = SyncView()
            self.sync_view.frame_requested.connect(self.request_frame)
            self.tabs.addTab(self.sync_view, "Sync")

        def rig_and_thresholds():
            from studio.gui.georeview.rig_view import RigView
            from studio.gui.georeview.thresholds import GeoThresholdsEditor

            self.rig_view = RigView()
            self.tabs.addTab(self.rig_view, "Rig 3-D")
            self.thresholds = GeoThresholdsEditor()
            self.thresholds.changed.connect(self.model.set_thresholds)
            self.thresholds.save_requested.connect(self.save_thresholds)
            self.tabs.addTab(self.thresholds, "Thresholds")
            self.built = True

        return [left, camera, pair, sync, rig_and_thresholds]

    def _ensure_built(self) -> None:
        if not self.built and not any(p.__name__ == "left" for p in self._queue):
            self._run_parts(self._build_parts())

    def panel_visible(self, on: bool) -> None:
        """The main window says when the panel's tab comes to the front: a session opened while
        it was behind is read only now (its corner detection is seconds of an engine worker that
        the other panels' jobs would otherwise wait for)."""
        self._front = on
        # built with the first session: without one there is nothing to review, and its plots
        # (≈ 20 ms of pyqtgraph set-up each) need not cost a window that is only being arranged
        if on and self._unread is not None:
            self.open_session(self._unread)

    # -- engine jobs ---------------------------------------------------------------------------------
    def _job(self, fn, *args, name: str, on_done, on_fail=None):
        bridge = self.window.engine_bridge.create(fn, *args, name=name)
        self.jobs.append(bridge)
        self.progress.show()
        bridge.progressed.connect(lambda f, m: (self.progress.setValue(int(f * 1000)),
                                                self.progress.setFormat(f"{m}  %p%")))

        def ended(value=None, error=None):
            if bridge in self.jobs:
                self.jobs.remove(bridge)
            if not self.jobs:
                self.progress.hide()
            if error is None:
                on_done(value)
            else:
                self.message.setText(f"<span style='color:{BADGE_COLOURS['fail']}'>{name} failed: {error}</span>")
                if on_fail is not None:
                    on_fail()

        bridge.finished.connect(lambda value: ended(value))
        bridge.failed.connect(lambda msg, tb: ended(error=str(bridge.job.error or msg).splitlines()[0]))
        bridge.cancelled.connect(lambda: ended(error="cancelled"))
        self.window.engine_bridge.start(bridge)
        return bridge

    def busy_reason(self) -> str:
        return "the geometry review is re-solving the rig" if self.model.resolving else ""

    def shutdown(self) -> None:
        for b in list(self.jobs):
            b.job.cancel()

    # -- a session -----------------------------------------------------------------------------------
    def open_session(self, path) -> None:
        self.root = Path(path)
        if not self._front:
            self._unread = self.root
            self.title.setText(f"Geometry and sync review — {self.root.name} (read when this panel is shown)")
            return
        self._unread = None
        self._ensure_built()
        self.title.setText(f"Geometry and sync review — reading {self.root.name}…")
        self._job(geo_review_steps.load_geometry_review, self.root, name=f"review geometry of {self.root.name}",
                  on_done=self._loaded)

    def _loaded(self, review) -> None:
        self._run_parts([lambda: self.model.load(review), self._fill_tree, self._show_notes,
                         lambda: self.thresholds.set_thresholds(self.model.thresholds),
                         lambda: self.sync_view.set_sync(review.sync, self.model.sync),
                         lambda: self.rig_view.set_rig(review.rig), self._select_first, self.ready.emit])

    def _show_notes(self) -> None:
        r = self.model.review
        parts = [f"{c}: {e}" for c, e in r.errors.items()] + r.notes
        self.notes.setText("<i>" + "<br>".join(parts) + "</i>" if parts else "")
        n = len(r.geometries)
        self.title.setText(f"Geometry and sync review — <b>{r.session.manifest.name}</b>: {n} camera(s) calibrated, "
                           f"{len(r.pairs)} pair(s), {len(r.sync)} synchronised recording(s)")
        self.report_button.setEnabled(True)

    def _refresh_later(self) -> None:
        if not self._refresh_pending and self.built:
            self._refresh_pending = True
            self._run_parts([self._refresh])

    def _refresh(self) -> None:
        self._refresh_pending = False
        self._fill_tree()
        self.resolve_button.setEnabled(self.model.pending() and not self.model.resolving)
        if self.subject is not None:
            self._show_subject(self.subject)

    def _fill_tree(self) -> None:
        m = self.model
        keep = self.subject
        self.tree.blockSignals(True)
        self.tree.clear()
        groups = (("Cameras", list(m.review.geometries) if m.review else []),
                  ("Pairs", list(m.review.pairs) if m.review else []),
                  ("Sync", [SYNC_SUBJECT] if m.review and m.review.sync else []))
        current = None
        for title, subjects in groups:
            top = QTreeWidgetItem([title])
            self.tree.addTopLevelItem(top)
            for s in subjects:
                v = m.verdict(s)
                d = m.decision(s)
                label = s + (f"  ({len(m.wanted.get(s, ()))} excluded)" if m.wanted.get(s) else "")
                item = QTreeWidgetItem([label, v.upper(), d.status])
                item.setData(0, Qt.ItemDataRole.UserRole, s)
                item.setBackground(1, QBrush(QColor(BADGE_COLOURS.get(v, BADGE_COLOURS["none"]))))
                item.setForeground(2, QBrush(QColor(REVIEW_COLOURS.get(d.status, "#9a9a9a"))))
                top.addChild(item)
                if s == keep:
                    current = item
            top.setExpanded(True)
        for c in range(3):
            self.tree.resizeColumnToContents(c)
        if current is not None:
            self.tree.setCurrentItem(current)
        self.tree.blockSignals(False)

    def _select_first(self) -> None:
        top = self.tree.topLevelItem(0)
        if top is not None and top.childCount():
            self.tree.setCurrentItem(top.child(0))

    def select(self, subject: str) -> None:
        """Show a subject (camera id, pair name or ``sync``), as if clicked in the list."""
        for i in range(self.tree.topLevelItemCount()):
            top = self.tree.topLevelItem(i)
            for j in range(top.childCount()):
                if top.child(j).data(0, Qt.ItemDataRole.UserRole) == subject:
                    self.tree.setCurrentItem(top.child(j))
                    return

    def _select(self, item) -> None:
        s = item.data(0, Qt.ItemDataRole.UserRole) if item is not None else None
        if s:
            self.subject = s
            self._run_parts([lambda: self._show_subject(s)])

    def _show_subject(self, s: str) -> None:
        m, r = self.model, self.model.review
        if r is None:
            return
        self.review_box.show_review(s, m.decision(s))
        if s in r.diagnostics:
            self.tabs.setCurrentWidget(self.camera_view)
            self._run_parts(self.camera_view.parts(s, r.diagnostics[s], r.residual_plots[s], r.frames.get(s),
                                                   m.cameras[s], m.wanted.get(s, set()), GEO_CHECKS)
                            + [self.shown.emit])
        elif s in r.pairs:
            self.pair_view.show_pair(r.pairs[s], m.pairs[s], GEO_CHECKS)
            self.tabs.setCurrentWidget(self.pair_view)
            self._run_parts([self.shown.emit])
        elif s == SYNC_SUBJECT:
            self.sync_view.set_sync(r.sync, m.sync)
            self.tabs.setCurrentWidget(self.sync_view)
            self._run_parts([self.shown.emit])

    def _tab_changed(self, index: int) -> None:
        if self.tabs.tabText(index) == "Rig 3-D":
            self._run_parts([self.rig_view.ensure_scene])

    # -- exclusions and re-solves ---------------------------------------------------------------------
    def toggle_views(self, camera: str, views: list, exclude: bool) -> None:
        changed = self.model.toggle(camera, list(views), exclude)
        if changed:
            self.message.setText(f"{camera}: {'excluded' if exclude else 'brought back'} {', '.join(changed)} — "
                                 "Re-solve (Ctrl+R) to see the rig without them")

    def resolve(self) -> None:
        from studio.app.geo_review_steps import resolve_geometry

        exclusions = self.model.begin_resolve()
        if exclusions is None:
            return
        self.resolve_button.setEnabled(False)
        n = sum(len(v) for v in exclusions.values())
        self.message.setText(f"re-solving the rig without {n} view(s)…")
        self._job(resolve_geometry, self.model.review, exclusions, name="re-solve the rig",
                  on_done=self._resolved, on_fail=lambda: self.model.resolve_ended(None))

    def _resolved(self, review) -> None:
        self.model.resolve_ended(review)
        self.message.setText("re-solved and saved; earlier decisions on these cameras are pending again")
        self._run_parts([lambda: self.rig_view.set_rig(review.rig), self.resolved.emit])

    # -- decisions and thresholds ------------------------------------------------------------------
    def decide(self, status: str, reviewer: str, note: str) -> None:
        from studio.app.geo_review_steps import save_decision

        s = self.subject
        problem = self.model.decision_problem(s or "", reviewer)
        if problem:
            self.message.setText(problem)
            return
        self._job(save_decision, self.root, s, status, reviewer, note, self.model.fit(s),
                  name=f"record the review of {s}", on_done=self._decided)

    def _decided(self, state) -> None:
        self.model.decided(state)
        self.message.setText("decision recorded in the session")
        self._run_parts([self.decided.emit])

    def save_thresholds(self, thresholds) -> None:
        from studio.app.geo_review_steps import save_geo_thresholds

        self.model.set_thresholds(thresholds)
        self._job(save_geo_thresholds, self.root, thresholds, name="save the geometry thresholds",
                  on_done=lambda t: (self.model.thresholds_stored(t), self.message.setText("thresholds saved")))

    # -- frames and the report -------------------------------------------------------------------
    def request_frame(self, recording: str, flash: int, camera: str) -> None:
        from studio.app.geo_review_steps import assembled_frame

        self._job(assembled_frame, self.root, recording, flash, camera, name=f"assemble {recording} flash {flash}",
                  on_done=lambda fv: self._run_parts([lambda: self.sync_view.show_frame(fv), self.frame_shown.emit]))

    def _choose_report(self) -> None:
        from PySide6.QtWidgets import QFileDialog

        path, _ = QFileDialog.getSaveFileName(self, "Export the geometry & sync report",
                                              str((self.root or Path.home()) / "geometry-review.html"), "HTML (*.html)")
        if path:
            self.export_report(path)

    def export_report(self, path) -> None:
        from studio.gui.georeview.report import report_parts

        self.report_button.setEnabled(False)
        self._run_parts(report_parts(self, Path(path)))
