"""The manual-corner path: show a chart frame of a camera, let the supervisor click the chart's four
corners (TL, TR, BR, BL) and store them for the pipeline's next run.

Used where the ``mcc`` detector failed or its cost was poor. After four clicks the chart's patch
centres are projected through the homography the corners define and drawn over the frame, so the
supervisor sees at once whether the corners are right (every dot inside its patch) before saving.
The frame itself is read by the panel in the engine; this widget only shows and collects.
"""

from __future__ import annotations

import numpy as np
import pyqtgraph as pg
from PySide6.QtCore import QPoint, QPointF, Qt, Signal
from PySide6.QtGui import QKeySequence, QShortcut
from PySide6.QtWidgets import QComboBox, QHBoxLayout, QLabel, QPushButton, QVBoxLayout, QWidget

from studio.gui.calibration.style import BACKGROUND

CORNER_NAMES = ("TL", "TR", "BR", "BL")
CORNER_COLOURS = ("#ff5a5a", "#4fd26b", "#5a8cff", "#ffd84f")


def homography(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """3×3 H with dst ~ H·src from four point pairs (direct linear transform)."""
    rows = []
    for (x, y), (u, v) in zip(src, dst):
        rows.append([-x, -y, -1, 0, 0, 0, u * x, u * y, u])
        rows.append([0, 0, 0, -x, -y, -1, v * x, v * y, v])
    _, _, vt = np.linalg.svd(np.asarray(rows, float))
    h = vt[-1].reshape(3, 3)
    return h / h[2, 2]


def project_patch_centres(chart_name: str, corners: np.ndarray) -> np.ndarray:
    """(P, 2) image positions of a chart's patch centres given its four corners (TL, TR, BR, BL)."""
    from studio.core.charts import chart

    c = chart(chart_name)
    card = np.array([[0, 0], [c.width_mm, 0], [c.width_mm, c.height_mm], [0, c.height_mm]], float)
    h = homography(card, np.asarray(corners, float))
    mm = c.patch_centres_mm()
    uv = np.column_stack([mm[:, 0] + c.width_mm / 2, c.height_mm / 2 - mm[:, 1], np.ones(len(mm))])
    p = uv @ h.T
    return p[:, :2] / p[:, 2:3]


class CornerPicker(QWidget):
    """Signals: ``frame_requested(camera, chart)``, ``save_requested(camera, chart, corners (4, 2))``,
    ``forget_requested(camera, chart)``."""

    frame_requested = Signal(str, str)
    save_requested = Signal(str, str, object)
    forget_requested = Signal(str, str)

    def __init__(self, parent=None):
        super().__init__(parent)
        self.camera_box, self.chart_box = QComboBox(), QComboBox()
        self.camera_box.currentTextChanged.connect(self._camera_changed)
        self.chart_box.currentTextChanged.connect(self._request_frame)
        self.undo_button = QPushButton("Undo")
        self.undo_button.setToolTip("Remove the last corner — Backspace")
        self.undo_button.clicked.connect(self.undo)
        self.clear_button = QPushButton("Clear")
        self.clear_button.clicked.connect(self.clear)
        self.save_button = QPushButton("Save corners")
        self.save_button.setToolTip("Store these corners in the session; the next calibration run uses them — Ctrl+S")
        self.save_button.clicked.connect(self.save)
        self.forget_button = QPushButton("Forget saved")
        self.forget_button.setToolTip("Drop the stored corners: the next run detects the chart again")
        self.forget_button.clicked.connect(self._forget)
        self.hint = QLabel("")
        self.hint.setWordWrap(True)
        bar = QHBoxLayout()
        for w in (QLabel("Camera"), self.camera_box, QLabel("Chart"), self.chart_box, self.undo_button,
                  self.clear_button, self.save_button, self.forget_button):
            bar.addWidget(w)
        bar.addStretch(1)
        self.graphics = pg.GraphicsLayoutWidget()
        self.graphics.setBackground(BACKGROUND)
        self.view = self.graphics.addViewBox(lockAspect=True, invertY=True)
        self.view.setMenuEnabled(False)
        self.image = pg.ImageItem(axisOrder="row-major")
        self.view.addItem(self.image)
        self.outline = pg.PlotCurveItem(pen=pg.mkPen("#ffffff", width=1.5))
        self.saved_outline = pg.PlotCurveItem(pen=pg.mkPen("#3fd0ff", width=1.5, style=Qt.PenStyle.DashLine))
        self.detected_outline = pg.PlotCurveItem(pen=pg.mkPen("#b07cff", width=1.2, style=Qt.PenStyle.DotLine))
        self.centres = pg.ScatterPlotItem(size=5, brush=pg.mkBrush("#ffffff"), pen=pg.mkPen("#000000"))
        self.markers = pg.ScatterPlotItem(size=12, pen=pg.mkPen("#000000", width=1.5))
        for item in (self.detected_outline, self.saved_outline, self.outline, self.centres, self.markers):
            self.view.addItem(item)
        self.labels = [pg.TextItem(n, color=c, anchor=(0.5, 1.3)) for n, c in zip(CORNER_NAMES, CORNER_COLOURS)]
        for t in self.labels:
            self.view.addItem(t)
            t.hide()
        self.graphics.scene().sigMouseClicked.connect(self._clicked)
        lay = QVBoxLayout(self)
        lay.setContentsMargins(0, 0, 0, 0)
        lay.addLayout(bar)
        lay.addWidget(self.hint)
        lay.addWidget(self.graphics, 1)
        for seq, fn in (("Backspace", self.undo), ("Ctrl+S", self.save)):
            sc = QShortcut(QKeySequence(seq), self)
            sc.setContext(Qt.ShortcutContext.WidgetWithChildrenShortcut)
            sc.activated.connect(fn)
        self.points: list[tuple[float, float]] = []
        self.frame: np.ndarray | None = None
        self.sources: dict[str, list[str]] = {}
        self.saved: dict[str, dict[str, np.ndarray]] = {}
        self.detected: dict[str, dict[str, np.ndarray]] = {}
        self.current = ("", "")
        self._update_overlay()

    # -- sources ------------------------------------------------------------------------------
    def set_sources(self, sources: dict[str, list[str]], saved: dict[str, dict[str, np.ndarray]],
                    detected: dict[str, dict[str, np.ndarray]] | None = None) -> None:
        """``sources``: camera → charts with footage; ``saved``: stored manual corners;
        ``detected``: corners the detector found (drawn dotted for comparison)."""
        self.sources, self.saved, self.detected = sources, saved, detected or {}
        cam = self.camera_box.currentText()
        self.camera_box.blockSignals(True)
        self.camera_box.clear()
        self.camera_box.addItems(list(sources))
        self.camera_box.blockSignals(False)
        if cam in sources:
            self.camera_box.setCurrentText(cam)
        self._camera_changed(self.camera_box.currentText(), request=False)
        if not sources:
            self.hint.setText("This session has no chart footage: nothing to place corners on.")

    def choose(self, camera: str, chart: str) -> None:
        """Select a camera and chart (requests its frame, once)."""
        self.camera_box.blockSignals(True)
        self.camera_box.setCurrentText(camera)
        self.camera_box.blockSignals(False)
        self._camera_changed(camera, request=False)
        self.chart_box.blockSignals(True)
        self.chart_box.setCurrentText(chart)
        self.chart_box.blockSignals(False)
        self._request_frame()

    def _camera_changed(self, camera: str, request: bool = True) -> None:
        self.chart_box.blockSignals(True)
        self.chart_box.clear()
        self.chart_box.addItems(self.sources.get(camera, []))
        self.chart_box.blockSignals(False)
        if request:
            self._request_frame()

    def _request_frame(self, *_args) -> None:
        cam, chart = self.camera_box.currentText(), self.chart_box.currentText()
        if cam and chart:
            self.hint.setText(f"Reading a frame of {cam}'s {chart} footage…")
            self.frame_requested.emit(cam, chart)

    # -- frame and clicks --------------------------------------------------------------------
    def set_frame(self, camera: str, chart: str, frame: np.ndarray) -> None:
        """Show ``frame`` (h, w, 3) uint8 code values; starts from the stored corners if any."""
        self.current = (camera, chart)
        self.frame = frame
        self.image.setImage(frame, levels=(0, 255))
        self.view.autoRange(padding=0.02)
        saved = self.saved.get(camera, {}).get(chart)
        self.points = [tuple(map(float, p)) for p in saved] if saved is not None else []
        self._update_overlay()

    def image_to_widget(self, x: float, y: float) -> QPoint:
        """Position in :attr:`graphics` (its viewport) of image pixel (x, y): where to click."""
        scene = self.view.mapViewToScene(QPointF(x, y))
        return self.graphics.mapFromScene(scene)

    def _clicked(self, event) -> None:
        if event.button() != Qt.MouseButton.LeftButton or self.frame is None:
            return
        p = self.view.mapSceneToView(event.scenePos())
        h, w = self.frame.shape[:2]
        if 0 <= p.x() <= w and 0 <= p.y() <= h:
            self.add_corner(p.x(), p.y())
            event.accept()

    def add_corner(self, x: float, y: float) -> None:
        if len(self.points) >= 4:   # a fifth click starts over: the supervisor is re-placing
            self.points = []
        self.points.append((float(x), float(y)))
        self._update_overlay()

    def undo(self) -> None:
        if self.points:
            self.points.pop()
            self._update_overlay()

    def clear(self) -> None:
        self.points = []
        self._update_overlay()

    def corners(self) -> np.ndarray | None:
        return np.asarray(self.points, float) if len(self.points) == 4 else None

    def save(self) -> None:
        corners = self.corners()
        if corners is not None and all(self.current):
            self.save_requested.emit(*self.current, corners)

    def _forget(self) -> None:
        if all(self.current):
            self.forget_requested.emit(*self.current)

    def _update_overlay(self) -> None:
        pts = np.asarray(self.points, float).reshape(-1, 2)
        self.markers.setData(pos=pts, brush=[pg.mkBrush(CORNER_COLOURS[i]) for i in range(len(pts))])
        for i, t in enumerate(self.labels):
            t.setVisible(i < len(pts))
            if i < len(pts):
                t.setPos(*pts[i])
        closed = np.vstack([pts, pts[:1]]) if len(pts) == 4 else pts
        self.outline.setData(closed[:, 0], closed[:, 1]) if len(closed) else self.outline.setData([], [])
        cam, chart = self.current
        for item, source in ((self.saved_outline, self.saved), (self.detected_outline, self.detected)):
            c = source.get(cam, {}).get(chart)
            if c is not None:
                c = np.vstack([c, c[:1]])
                item.setData(c[:, 0], c[:, 1])
            else:
                item.setData([], [])
        self.centres.setData(pos=np.empty((0, 2)))
        n = len(pts)
        if self.frame is None:
            self.hint.setText("Choose a camera and chart.")
        elif n < 4:
            self.hint.setText(f"Click the chart's {CORNER_NAMES[n]} corner ({n}/4; Backspace undoes). "
                              "Dashed blue: stored corners; dotted violet: the detector's.")
        else:
            try:
                self.centres.setData(pos=project_patch_centres(chart, pts))
                check = "every white dot should sit inside its patch"
            except KeyError:
                check = "unknown chart layout: no patch preview"
            self.hint.setText(f"Four corners placed: {check}. Save (Ctrl+S) stores them for the next run.")
        self.save_button.setEnabled(n == 4)
