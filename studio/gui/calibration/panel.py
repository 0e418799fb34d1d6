"""The calibration review panel: supervisors judge each camera's radiometric calibration.

Left: the rig's cameras with pass/warn/fail badges against editable thresholds, and the
accept/reject decision. Right, per camera: the response curves with ±1σ bands (or one channel
compared across cameras), the chart with captured vs reconstructed swatches and held-out ΔE laid
out on it, the tone curve with its samples, residual diagnostics, the sortable patch table with the
statistics beside the baselines, and the manual-corner view. Excluding or including a patch
(table checkbox, Del/Ins, context menu, or a click on the chart) re-solves that camera in the
engine at once and stores the result; several quick clicks coalesce into one more re-solve.

The state and the rules (verdicts, exclusions, queued re-solves, when a decision may be recorded)
are :class:`studio.app.review.ReviewModel`'s; every file access and every fit runs in the engine
(:mod:`studio.app.review_steps`); the panel only binds them to widgets on the GUI thread. Errors (no calibrations, a damaged file, a missing video)
are shown in the banner above the views and never raise out of a slot.

Scriptable API (used by the tests and the main window): :meth:`open_session`, :meth:`select_camera`,
:meth:`toggle_patch`, :meth:`exclude_patches`, :meth:`resolve`, :meth:`review`,
:meth:`set_thresholds`, :meth:`save_thresholds`, :meth:`load_chart_frame`, :meth:`save_corners`,
:meth:`export_report`; the signals below tell when the asynchronous steps end.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PySide6.QtCore import Qt, QTimer, Signal
from PySide6.QtGui import QKeySequence, QShortcut
from PySide6.QtWidgets import (QFileDialog, QHBoxLayout, QLabel, QProgressBar, QPushButton,
                               QSplitter, QTabWidget, QVBoxLayout, QWidget)

from studio.app import review_steps as steps
from studio.app.review import ReviewModel
from studio.calibration.result import CameraCalibration, Thresholds
from studio.gui.bridge import show_progress
from studio.gui.calibration.camera_list import CameraList
from studio.gui.calibration.chart_view import ChartView
from studio.gui.calibration.corners import CornerPicker
from studio.gui.calibration.patch_table import PatchTableView
from studio.gui.calibration.residual_plot import ResidualPlot
from studio.gui.calibration.response_plot import ResponsePlot
from studio.gui.calibration.review_box import ReviewBox
from studio.gui.calibration.stats_view import StatsView
from studio.gui.calibration.thresholds_editor import ThresholdsEditor
from studio.gui.calibration.tone_plot import TonePlot

TITLE = "Calibration review"
#: the plots of a camera (and of a report) are drawn a part at a time, each painted at once and
#: the next started this long after it ended: the event loop goes idle in between (input handled,
#: other timers run), so no burst of GUI-thread work is more than one part and its paint
STAGE_GAP_MS = 15
PROGRESS_MS = 150   # the progress bar follows a job this often at most
#: the banner's text on its own background, legible whatever the window's palette
BANNER_STYLES = {kind: f"QLabel {{ background:{bg}; color:{fg}; border-radius:3px; padding:4px 8px; }}"
                 for kind, (bg, fg) in {"info": ("#2d333b", "#e6edf3"), "ok": ("#12361f", "#9be9b8"),
                                        "warn": ("#3d2e00", "#f5c451"), "error": ("#4a1719", "#ffb3ae")}.items()}
BANNER_EMPTY = "QLabel { background: transparent; padding:4px 8px; }"


def _splitter(orientation, *widgets, sizes=None) -> QSplitter:
    s = QSplitter(orientation)
    for w in widgets:
        s.addWidget(w)
    if sizes:
        s.setSizes(sizes)
    return s


class CalibrationPanel(QWidget):
    """The panel. ``solver(cal, excluded) -> CameraCalibration`` re-fits a camera (default: the
    pipeline's ``resolve``, imported lazily)."""

    session_loaded = Signal(str)
    resolved = Signal(str)              # camera whose re-solve was stored
    review_saved = Signal(str, str)     # camera, status
    thresholds_saved = Signal()
    frame_loaded = Signal(str, str)     # camera, chart
    corners_saved = Signal(str, str)    # camera, chart
    report_written = Signal(str)
    step_failed = Signal(str)
    views_drawn = Signal(str)           # camera whose plots are all drawn

    def __init__(self, window, solver: steps.Solver | None = None):
        super().__init__()
        self.window = window
        self.solver: steps.Solver = solver or steps.default_solver
        self.model = ReviewModel()
        self.camera: str | None = None
        self._dirty = False
        self._jobs: dict[str, object] = {}      # slot ("resolve" / "io") → running JobBridge
        self._report = None                     # (path, snapshot, image generator) while rendering
        self._frame_next: tuple[str, str] | None = None   # chart frame asked for while busy
        self._pending_progress: tuple[float, str] | None = None
        self._progress_timer = QTimer(self)
        self._progress_timer.setSingleShot(True)
        self._progress_timer.timeout.connect(self._apply_progress)
        self._report_timer = QTimer(self)   # one report plot per step, STAGE_GAP_MS after the last ended
        self._report_timer.setSingleShot(True)
        self._report_timer.timeout.connect(self._report_step)
        self._build()
        self._set_message("Open a session (File → Open session…, Ctrl+O) to review its radiometric calibrations.")

    # -- layout ------------------------------------------------------------------------------
    def _build(self) -> None:
        self.open_button = QPushButton("Open session…")
        self.open_button.setToolTip("Open a capture session folder (the studio's session) — Ctrl+O")
        self.open_button.clicked.connect(self._open_dialog)
        self.session_label = QLabel("no session")
        self.resolve_button = QPushButton("Re-solve")
        self.resolve_button.setToolTip("Re-fit the selected camera with its current exclusions — Ctrl+R")
        self.resolve_button.clicked.connect(lambda: self.resolve())
        self.cancel_button = QPushButton("Cancel")
        self.cancel_button.setToolTip("Stop the running step; nothing is saved — Esc")
        self.cancel_button.clicked.connect(self.cancel)
        self.export_button = QPushButton("Export report…")
        self.export_button.setToolTip("Write an HTML report with every camera's plots — Ctrl+E")
        self.export_button.clicked.connect(self._export_dialog)
        self.progress = QProgressBar()
        self.progress.setRange(0, 1000)
        self.progress.setFormat("idle")
        self.progress.setTextVisible(True)
        self.progress.setFixedWidth(300)
        bar = QHBoxLayout()
        bar.addWidget(self.open_button)
        bar.addWidget(self.session_label, 1)
        for w in (self.resolve_button, self.cancel_button, self.export_button, self.progress):
            bar.addWidget(w)
        self.banner = QLabel("")
        self.banner.setWordWrap(True)
        self.banner.setMinimumHeight(self.banner.fontMetrics().height() + 10)   # one line, always there
        self.banner.setTextInteractionFlags(Qt.TextInteractionFlag.TextSelectableByMouse)

        self.camera_list = CameraList()
        self.camera_list.camera_selected.connect(self.select_camera)
        self.thresholds_editor = ThresholdsEditor()
        # spin-box steps come fast: the badges follow once the edits pause (80 ms)
        self._threshold_timer = QTimer(self)
        self._threshold_timer.setSingleShot(True)
        self._threshold_timer.setInterval(80)
        self._threshold_timer.timeout.connect(lambda: self.set_thresholds(self.thresholds_editor.thresholds()))
        self.thresholds_editor.changed.connect(lambda _t: self._threshold_timer.start())
        self.thresholds_editor.save_requested.connect(lambda t: self.save_thresholds(t))
        self.review_box = ReviewBox()
        self.review_box.decided.connect(self.review)
        left = QWidget()
        ll = QVBoxLayout(left)
        ll.setContentsMargins(0, 0, 0, 0)
        ll.addWidget(QLabel("<b>Cameras</b> (select one to review; badges against the thresholds below)"))
        ll.addWidget(self.camera_list)
        self.stats_view = StatsView()
        # statistics and thresholds share a tab box: the left column must fit a 950 px window
        self.side_tabs = QTabWidget()
        self.side_tabs.addTab(self.stats_view, "Statistics")
        self.side_tabs.addTab(self.thresholds_editor, "Thresholds")
        ll.addWidget(self.side_tabs, 1)
        ll.addWidget(self.review_box)
        left.setMinimumWidth(560)

        self.response_plot = ResponsePlot()
        self.chart_view = ChartView()
        self.chart_view.patch_clicked.connect(self.toggle_patch)
        self.tone_plot = TonePlot()
        self.residual_plot = ResidualPlot()
        top = _splitter(Qt.Orientation.Horizontal, self.response_plot, self.chart_view, sizes=[500, 600])
        bottom = _splitter(Qt.Orientation.Horizontal, self.tone_plot, self.residual_plot, sizes=[500, 600])
        overview = _splitter(Qt.Orientation.Vertical, top, bottom, sizes=[470, 430])
        self.patch_table = PatchTableView()
        self.patch_table.exclusion_requested.connect(self.exclude_patches)
        self.patch_table.patch_selected.connect(self.chart_view.select_patch)
        self.corner_picker = CornerPicker()
        self.corner_picker.frame_requested.connect(self.load_chart_frame)
        self.corner_picker.save_requested.connect(self.save_corners)
        self.corner_picker.forget_requested.connect(lambda cam, chart: self.save_corners(cam, chart, None))
        self.tabs = QTabWidget()
        self.tabs.addTab(overview, "Overview")
        self.tabs.addTab(self.patch_table, "Patches")
        self.tabs.addTab(self.corner_picker, "Chart corners")
        self.tabs.currentChanged.connect(
            lambda _i: self._corners_follow_camera() if self.tabs.currentWidget() is self.corner_picker else None)

        split = _splitter(Qt.Orientation.Horizontal, left, self.tabs, sizes=[560, 1040])
        split.setStretchFactor(1, 1)
        lay = QVBoxLayout(self)
        lay.addLayout(bar)
        lay.addWidget(self.banner)
        lay.addWidget(split, 1)
        for seq, fn in (("Ctrl+R", self.resolve), ("Ctrl+E", self._export_dialog),
                        ("Escape", self.cancel), ("Ctrl+Shift+A", lambda: self.review_box.decide("accepted")),
                        ("Ctrl+Shift+J", lambda: self.review_box.decide("rejected"))):
            sc = QShortcut(QKeySequence(seq), self)
            sc.setContext(Qt.ShortcutContext.WidgetWithChildrenShortcut)
            sc.activated.connect(fn)
        self._update_buttons()

    # -- the model's state, for scripts and tests ----------------------------------------------
    root = property(lambda self: self.model.root)
    session = property(lambda self: self.model.session)
    cals = property(lambda self: self.model.cals)
    errors = property(lambda self: self.model.errors)
    checks = property(lambda self: self.model.checks)
    thresholds = property(lambda self: self.model.thresholds)
    wanted = property(lambda self: self.model.wanted)

    # -- session -----------------------------------------------------------------------------
    def open_session(self, path: str | Path) -> None:
        """Read a session's calibrations in the engine (``session_loaded`` when shown)."""
        if "resolve" in self._jobs:   # its result belongs to the session on screen
            self._fail("wait for the re-solve to finish (or cancel it with Esc) before opening another session")
            return
        self._set_message(f"Opening {path}…")
        self._submit("io", steps.load_session, Path(path), name=f"open {Path(path).name}",
                     on_done=self._session_ready)

    def _session_ready(self, loaded: steps.LoadedSession) -> None:
        self.model.load(loaded)
        self.thresholds_editor.set_thresholds(loaded.thresholds)
        m = self.session.manifest
        self.session_label.setText(f"<b>{m.name}</b> — {self.root} · {len(self.cals)} of "
                                   f"{len(m.rig.cameras)} cameras calibrated")
        problems = [f"{cam}: {msg}" for cam, msg in self.errors.items()]
        problems += [e for e in (loaded.threshold_error, loaded.corner_error) if e]
        if not self.cals and not self.errors:
            self._set_message(f"No radiometric calibrations in this session yet. Run "
                              f"<code>studio calibrate radiometric {self.root}</code>, then open it again.", "warn")
        elif problems:
            self._set_message("Some files could not be read (the other cameras are shown):<br>"
                              + "<br>".join(problems), "error")
        else:
            self._set_message("")
        sources: dict[str, list[str]] = {}
        for capture in m.calibration.charts:
            for cam in capture.videos:
                sources.setdefault(cam, []).append(capture.chart)
        self.corner_picker.set_sources(sources, loaded.corners, self._detected_corners())
        self.camera = None
        self._refresh_checks()
        first = next(iter(self.cals), None)
        if first is not None:
            self.select_camera(first)
        else:
            self._show_camera()
        self.session_loaded.emit(str(self.root))

    def _detected_corners(self) -> dict[str, dict[str, np.ndarray]]:
        out: dict[str, dict[str, np.ndarray]] = {}
        for cam, cal in self.cals.items():
            for chart, det in cal.detections.items():
                c = np.asarray(det.get("corners", []), float) if isinstance(det, dict) else np.empty(0)
                if c.shape == (4, 2):
                    out.setdefault(cam, {})[chart] = c
        return out

    def filters(self) -> dict[str, str | None]:
        return self.model.filters()

    def camera_rows(self) -> list[tuple[str, str]]:
        return self.model.camera_rows()

    # -- selection and display ---------------------------------------------------------------
    def select_camera(self, camera: str) -> None:
        if camera not in self.cals:
            self._set_message(self.errors.get(camera, f"{camera} has no radiometric calibration yet; run "
                                              f"studio calibrate radiometric {self.root} --camera {camera}"), "warn")
            return
        self.camera = camera
        if self.camera_list.current_camera() != camera:
            self.camera_list.select(camera, emit=False)
        self._show_camera()
        if self.tabs.currentWidget() is self.corner_picker:
            self._corners_follow_camera()

    def _corners_follow_camera(self) -> None:
        """Show the selected camera's chart frame in the corner view, if it has chart footage."""
        charts = self.corner_picker.sources.get(self.camera)
        if charts and self.corner_picker.current[0] != self.camera and "io" not in self._jobs:
            self.corner_picker.choose(self.camera, charts[0])

    def pending(self, camera: str | None = None) -> set[str]:
        """Patches whose exclusion the supervisor changed and whose re-solve has not been stored."""
        return self.model.pending(camera or self.camera)

    def _refresh_checks(self) -> None:
        rows = [(cam, desc, self.checks.get(cam), self.cals[cam].review.status if cam in self.cals else "")
                for cam, desc in self.camera_rows()]
        self.camera_list.set_rows(rows)
        self.camera_list.fit_rows()

    def showEvent(self, event) -> None:  # noqa: N802 (Qt API)
        super().showEvent(event)
        if self._dirty:
            self._show_camera()

    def panel_visible(self, on: bool) -> None:
        """The main window: this panel's dock came to the front (or went behind another)."""
        self._hidden = not on
        if on and self._dirty:
            self._show_camera()

    def on_screen(self) -> bool:
        return self.isVisible() and not getattr(self, "_hidden", False)

    def _show_camera(self) -> None:
        """Draw the selected camera in every view — only when the panel can be seen: a panel
        tabbed behind another draws when it is brought to the front (drawing all eight views of a
        camera is ≈ 0.15 s of GUI-thread time, which a session opened elsewhere must not cost)."""
        if not self.on_screen():
            self._dirty = True
            self._update_buttons()
            return
        self._dirty = False
        cal = self.cals.get(self.camera)
        outliers = set(self.checks[self.camera].outliers) if cal is not None else set()
        pending = self.pending()
        plots = self.model.plots.get(self.camera) if cal is not None else None   # arrays made in the engine
        self.chart_view.set_calibration(cal, self.thresholds, outliers, pending)
        self.review_box.show_review(self.camera, cal.review if cal is not None else None)
        self._update_buttons()
        # the patch table and the plots follow, a part per step (all at once held the GUI thread
        # 0.15-0.6 s): ``views_drawn`` when the last is in
        thresholds, cals, camera = self.thresholds, self.cals, self.camera
        self._stages = [(self.stats_view, lambda: self.stats_view.set_calibration(cal)),
                        (self.patch_table, lambda: self.patch_table.set_calibration(
                            cal, outliers, pending, plots.patches if plots else None)),
                        (self.response_plot, lambda: self.response_plot.set_data(cals, camera, self.filters(),
                                                                                 legend_later=False)),
                        (self.response_plot, self.response_plot.flush_legend),
                        *((self.tone_plot, f) for f in self.tone_plot.stages(cal, thresholds, plots.tone if plots else None)),
                        *((self.residual_plot, f) for f in self.residual_plot.stages(
                            cal, thresholds, plots.residuals if plots else None))]
        self._stage_gen = getattr(self, "_stage_gen", 0) + 1
        QTimer.singleShot(STAGE_GAP_MS, self, lambda g=self._stage_gen: self._next_stage(g))

    def _next_stage(self, generation: int) -> None:
        if generation != self._stage_gen:
            return   # a newer camera was asked for: its own stages run
        if self._stages:
            widget, stage = self._stages.pop(0)
            stage()
            # painted now, inside this step: left to the next paint event it ran just before the
            # following step, and the two made one burst of GUI-thread work
            widget.repaint()
        if self._stages:
            QTimer.singleShot(STAGE_GAP_MS, self, lambda: self._next_stage(generation))
        else:
            self.views_drawn.emit(self.camera or "")

    def set_thresholds(self, thresholds: Thresholds) -> None:
        """Apply thresholds to the badges and views now (not saved: see :meth:`save_thresholds`)."""
        if not self.model.set_thresholds(thresholds):
            return
        if self.thresholds_editor.thresholds() != thresholds:
            self.thresholds_editor.set_thresholds(thresholds)
        self._refresh_checks()
        if self.camera in self.cals:   # the views in a step of their own
            QTimer.singleShot(STAGE_GAP_MS, self, lambda: self._show_camera() if self.thresholds is thresholds else None)

    def save_thresholds(self, thresholds: Thresholds | None = None) -> None:
        """Store the thresholds in the session (``thresholds_saved`` when written)."""
        if self.root is None:
            self._fail("open a session first")
            return
        if thresholds is not None:
            self.set_thresholds(thresholds)
        self._submit("io", steps.save_thresholds, self.root, self.thresholds, name="save thresholds",
                     on_done=lambda t: (self.model.thresholds_stored(t),
                                        self._set_message("Thresholds saved in the session.", "ok"),
                                        self.thresholds_saved.emit()))

    # -- exclusions and re-solve -------------------------------------------------------------
    def toggle_patch(self, key: str) -> None:
        """Exclude a used patch or include an excluded one (then re-solve)."""
        cam = self.camera
        if cam is None:
            return
        self.exclude_patches([key], key not in self.wanted.get(cam, set()))

    def exclude_patches(self, keys: list[str], exclude: bool = True) -> None:
        """Exclude (or include) patches of the selected camera and re-solve it in the engine."""
        cam = self.camera
        if cam not in self.cals:
            return
        changed, refused = self.model.toggle(cam, keys, exclude)
        if refused:
            p = self.cals[cam].patches
            flag = dict(zip((p.key(i) for i in range(len(p))), p.flag)).get(refused[0], "unknown")
            self._set_message(f"{', '.join(refused)}: left out by the measurement ({flag}); "
                              "re-measure the chart to use it.", "warn")
        if not changed:
            return
        self._show_camera()
        self.resolve(cam)

    def resolve(self, camera: str | None = None) -> None:
        """Re-fit ``camera`` (default: the selected one) without its excluded patches, store it,
        show it (``resolved`` when done). While one runs, a further request is queued."""
        cam = camera or self.camera
        if cam not in self.cals:
            return
        excluded = self.model.begin_resolve(cam)
        if excluded is None:
            self.progress.setFormat(f"re-solve of {cam} queued…")
            return
        self._submit("resolve", steps.resolve_camera, self.root, self.cals[cam], excluded, self.solver,
                     name=f"re-solve {cam}", on_done=self._resolved)

    def _resolved(self, resolved: steps.ResolvedCamera) -> None:
        cal = resolved.cal
        cam = cal.camera
        nxt = self.model.resolve_ended(cal, resolved.plots)
        self._refresh_checks()
        if cam == self.camera:
            self._show_camera()
        s = cal.stats
        self._set_message(f"{cam} re-solved without {len(cal.excluded)} patches and saved: held-out ΔE₀₀ median "
                          f"{s.get('heldout_median_de', float('nan')):.2f}, p95 {s.get('heldout_p95_de', float('nan')):.2f}. "
                          "Review it again.", "ok")
        self._manifest_written()
        self.resolved.emit(cam)
        if nxt is not None:
            self.resolve(nxt)

    # -- review ------------------------------------------------------------------------------
    def review(self, status: str, reviewer: str = "", note: str = "", camera: str | None = None) -> None:
        """Record ``accepted`` / ``rejected`` for a camera (``review_saved`` when stored)."""
        cam = camera or self.camera
        if cam is None:
            self._fail("select a calibrated camera to review")
            return
        problem = self.model.decision_problem(cam, reviewer)
        if problem:
            self._fail(problem)
            return

        def done(cal):
            self.model.reviewed(cal)
            self._refresh_checks()
            if cal.camera == self.camera:
                self.review_box.show_review(cal.camera, cal.review)
            self._set_message(f"{cal.camera} {status} by {reviewer}.", "ok")
            self._manifest_written()
            self.review_saved.emit(cal.camera, status)

        self._submit("io", steps.save_review, self.root, cam, status, reviewer, note, name=f"review {cam}",
                     on_done=done)

    # -- manual corners ----------------------------------------------------------------------
    def load_chart_frame(self, camera: str, chart: str) -> None:
        """Read a frame of ``camera``'s ``chart`` footage for the corner view (``frame_loaded``)."""
        if self.session is None:
            return
        if "io" in self._jobs:   # e.g. another frame still being read: show the latest choice next
            self._frame_next = (camera, chart)
            return
        capture = next((c for c in self.session.manifest.calibration.charts
                        if c.chart == chart and camera in c.videos), None)
        if capture is None:
            self._fail(f"{camera} has no {chart} footage in this session")
            return
        path = self.session.path(capture.videos[camera].path)

        def done(frame):
            self.corner_picker.set_frame(camera, chart, frame)
            self.frame_loaded.emit(camera, chart)

        self._submit("io", steps.read_chart_frame, path, name=f"read {camera} {chart} frame", on_done=done)

    def save_corners(self, camera: str, chart: str, corners) -> None:
        """Store (``None``: forget) manual corners (4, 2) for the pipeline's next run."""
        if self.root is None:
            return

        def done(all_corners):
            self.corner_picker.saved = all_corners
            self.corner_picker._update_overlay()
            what = "saved; the next calibration run uses them" if corners is not None else "forgotten"
            self._set_message(f"{camera}'s {chart} corners {what}.", "ok")
            self.corners_saved.emit(camera, chart)

        self._submit("io", steps.save_corners, self.root, camera, chart, corners,
                     name=f"save {camera} corners", on_done=done)

    # -- report ------------------------------------------------------------------------------
    def export_report(self, path: str | Path) -> None:
        """Write the HTML report to ``path`` (``report_written(path)`` when on disk).

        The plots are drawn one per event-loop turn (Qt widgets live on the GUI thread, so this
        part cannot go to the engine; in small steps the GUI stays responsive), then the file is
        written in the engine."""
        from studio.gui.calibration import report

        if self.session is None or not self.cals:
            self._fail("open a session with calibrations before exporting a report")
            return
        if self._report is not None:
            self._fail("a report is already being rendered")
            return
        snapshot = (dict(self.cals), self.thresholds, self.filters(), self.camera_rows())
        self._report = (Path(path), snapshot, report.render_images(*snapshot[:3]))
        self._update_buttons()
        self._report_timer.start(STAGE_GAP_MS)   # one plot per turn, the loop idle between them

    def _report_step(self) -> None:
        from studio.gui.calibration import report

        path, (cals, thresholds, _filters, cameras), gen = self._report
        try:
            fraction, message = next(gen)
            self._progress_later(fraction * 0.9, f"{message}  %p%")
            self._report_timer.start(STAGE_GAP_MS)
            return
        except StopIteration as stop:
            comparison, images = stop.value   # RGB arrays: encoded as PNG in the engine
        except Exception as exc:  # noqa: BLE001 — a plot that cannot be drawn must not leave the panel stuck
            import traceback

            self._report_timer.stop()
            self._report = None
            self._update_buttons()
            self._fail(f"could not render the report: {exc}", traceback.format_exc())
            return
        self._report_timer.stop()
        self._report = None
        m = self.session.manifest
        saved, root = self.model.thresholds_saved, str(self.root)

        def text() -> str:   # on the engine's worker: PNG encoding and the HTML, no Qt, no widget
            pngs, camera_pngs = report.encode_images(comparison, images)
            return report.build_report(m.name, root, report.sections_for(cameras, cals, thresholds, camera_pngs),
                                       thresholds, pngs, m.source, thresholds_saved=saved)

        def done(out):
            self._set_message(f"Report written to {out}", "ok")
            self.report_written.emit(str(out))

        self._submit("io", steps.write_report, path, text, name=f"write {path.name}", on_done=done)

    # -- dialogs -----------------------------------------------------------------------------
    def _open_dialog(self) -> None:
        chooser = getattr(self.window, "_choose_session", None)   # the studio's session: every panel follows
        if callable(chooser):
            chooser()
            return
        folder = QFileDialog.getExistingDirectory(self, "Open capture session")
        if folder:
            self.open_session(folder)

    def _export_dialog(self) -> None:
        if self.session is None:
            return
        default = str(self.root / "calibration" / "radiometric" / "review.html")
        path, _ = QFileDialog.getSaveFileName(self, "Export calibration report", default, "HTML (*.html)")
        if path:
            self.export_report(path)

    # -- engine plumbing ---------------------------------------------------------------------
    def _submit(self, slot: str, fn, *args, name: str, on_done) -> None:
        if slot in self._jobs:
            self._fail(f"wait for “{self._jobs[slot].job.name}” to finish (or cancel it with Esc)")
            return
        bridge = self.window.engine_bridge.create(fn, *args, name=name)
        self._jobs[slot] = bridge
        self._show_progress(0.0, f"{name}: %p%")
        bridge.progressed.connect(lambda f, m: self._progress_later(f, f"{m or name}  %p%"))
        bridge.finished.connect(lambda value: self._job_ended(slot, bridge, on_done, value))
        bridge.failed.connect(lambda msg, tb: self._job_ended(slot, bridge, None, None, f"{name} failed: {msg}", tb))
        bridge.cancelled.connect(lambda: self._job_ended(slot, bridge, None, None, cancelled=name))
        self._update_buttons()
        self.window.engine_bridge.start(bridge)

    def _job_ended(self, slot, bridge, on_done, value, error: str = "", details: str = "", cancelled: str = ""):
        if self._jobs.get(slot) is bridge:
            del self._jobs[slot]
        nxt = self.model.resolve_ended(None) if slot == "resolve" and (error or cancelled) else None
        self._update_buttons()
        if error:
            self._show_progress(self.progress.value() / 1000, "failed")
            self._fail(error, details)
            if slot == "resolve":   # show the stored state again: the failed exclusions stay pending
                self._show_camera()
        elif cancelled:
            self._show_progress(self.progress.value() / 1000, f"{cancelled} cancelled")
            self._set_message(f"{cancelled} cancelled; nothing was saved.", "warn")
            if slot == "resolve":
                self._show_camera()
        else:
            self._show_progress(1.0, f"{bridge.job.name}: done in {bridge.job.elapsed:.2f} s")
            try:
                on_done(value)
            except Exception as exc:  # noqa: BLE001 — a slot must never take the GUI down; say what went wrong
                import traceback

                self._fail(f"{bridge.job.name}: could not show the result ({exc})", traceback.format_exc())
        if nxt is not None and not cancelled:
            self.resolve(nxt)
        if slot == "io" and "io" not in self._jobs and self._frame_next is not None:
            camera, chart = self._frame_next
            self._frame_next = None
            self.load_chart_frame(camera, chart)

    def _show_progress(self, fraction: float, text: str) -> None:
        self._progress_timer.stop()
        self._pending_progress = None
        show_progress(self.progress, int(fraction * 1000), text)

    def _progress_later(self, fraction: float, text: str) -> None:
        """Show a job's progress at most every PROGRESS_MS: a QProgressBar repaints itself at
        once on every change (5-8 ms each), and a step reports dozens of them."""
        self._pending_progress = (fraction, text)
        if not self._progress_timer.isActive():
            self._progress_timer.start(PROGRESS_MS)

    def _apply_progress(self) -> None:
        if self._pending_progress is not None:
            self._show_progress(*self._pending_progress)

    def _update_buttons(self) -> None:
        have = self.camera in self.cals
        self.resolve_button.setEnabled(have and "resolve" not in self._jobs)
        self.cancel_button.setEnabled(bool(self._jobs) or self._report is not None)
        self.export_button.setEnabled(bool(self.cals) and self._report is None)
        for b in (self.review_box.accept_button, self.review_box.reject_button):
            b.setEnabled(have and "io" not in self._jobs)

    def cancel(self) -> None:
        if self._report is not None:
            self._report_timer.stop()
            self._report = None
            self._set_message("report cancelled; nothing was written.", "warn")
            self._update_buttons()
        for bridge in list(self._jobs.values()):
            bridge.job.cancel()
        self.model.cancel_queued()
        if self._jobs:
            self.progress.setFormat("cancelling…")

    def _set_message(self, html: str, kind: str = "info") -> None:
        # the banner keeps its place when empty: showing and hiding it moved every view below it,
        # and re-laying out and repainting all of them took 60-110 ms of GUI thread per message
        style = BANNER_STYLES[kind] if html else BANNER_EMPTY
        if self.banner.styleSheet() != style:
            self.banner.setStyleSheet(style)
        self.banner.setText(html)
        self.message = html

    def _fail(self, message: str, details: str = "") -> None:
        self._set_message(message, "error")
        show = getattr(self.window, "show_error", None)
        if show is not None and details:   # tracebacks go to a (non-modal) box; plain messages stay in the banner
            show(TITLE, message, details)
        self.step_failed.emit(message)

    def _manifest_written(self) -> None:
        """A step of this panel recorded an artifact: the studio's other panels re-read it."""
        reload = getattr(self.window, "reload_session", None)
        if callable(reload):
            reload()

    def shutdown(self) -> None:
        """Called by the main window on close: stop any running step."""
        self.cancel()


__all__ = ["CalibrationPanel"]
