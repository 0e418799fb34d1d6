"""The strobe sync's review: per camera of a recording, the rig log's flashes against those the
camera recorded (timeline), the edge residuals, the clock's offset, drift and readout, the
warnings; and one assembled (virtual global-shutter) frame with the row where its flash splits
between two file frames, beside the per-row weight and purity."""

from __future__ import annotations

import numpy as np
import pyqtgraph as pg
from PySide6.QtCore import Qt, Signal
from PySide6.QtWidgets import (QComboBox, QHBoxLayout, QLabel, QPushButton, QSpinBox, QSplitter, QTableWidget,
                               QTableWidgetItem, QVBoxLayout, QWidget)

from studio.gui.calibration.style import BACKGROUND, BADGE_COLOURS

FOUND, LOGGED, MISSED = "#4fd26b", "#9a9a9a", BADGE_COLOURS["fail"]
COLUMNS = ("camera", "status", "frame 0 after REC (ms)", "period (s)", "drift (ppm)", "readout (ms)",
           "edge RMS (µs)", "flashes found", "badge", "warnings")


class SyncView(QWidget):
    """``frame_requested(recording, flash, camera)`` asks the panel for an assembled frame."""

    frame_requested = Signal(str, int, str)

    def __init__(self, parent=None):
        super().__init__(parent)
        layout = QVBoxLayout(self)
        layout.setContentsMargins(0, 0, 0, 0)
        row = QHBoxLayout()
        row.addWidget(QLabel("Recording"))
        self.recording = QComboBox()
        self.recording.currentTextChanged.connect(self._show_recording)
        row.addWidget(self.recording, 1)
        layout.addLayout(row)
        split = QSplitter(Qt.Orientation.Vertical)
        plots = self.plots = pg.GraphicsLayoutWidget()
        plots.setBackground(BACKGROUND)
        self.timeline = plots.addPlot(title="Flashes: rig log (grey) · recorded (green) · missed (red ×)")
        self.timeline.setLabel("bottom", "rig time (s)")
        self.timeline.getAxis("left").setStyle(tickLength=0)
        plots.nextRow()
        self.residuals = plots.addPlot(title="Strobe edges: residual of the clock fit (µs)")
        self.residuals.setLabel("bottom", "rig time (s)")
        self.residuals.setXLink(self.timeline)
        split.addWidget(plots)
        self.table = QTableWidget(0, len(COLUMNS))
        self.table.setHorizontalHeaderLabels(list(COLUMNS))
        self.table.verticalHeader().setVisible(False)
        self.table.cellClicked.connect(lambda r, _c: self._pick_camera(r))
        split.addWidget(self.table)
        frame = QWidget()
        fl = QVBoxLayout(frame)
        fl.setContentsMargins(0, 0, 0, 0)
        ctl = QHBoxLayout()
        ctl.addWidget(QLabel("Assembled frame of"))
        self.camera = QComboBox()
        ctl.addWidget(self.camera)
        ctl.addWidget(QLabel("flash"))
        self.flash = QSpinBox()
        self.flash.setRange(0, 0)
        ctl.addWidget(self.flash)
        self.show_button = QPushButton("Show")
        self.show_button.clicked.connect(self._request)
        ctl.addWidget(self.show_button)
        self.frame_caption = QLabel("—")
        self.frame_caption.setWordWrap(True)   # a long caption must not widen the panel
        ctl.addWidget(self.frame_caption, 1)
        fl.addLayout(ctl)
        pics = pg.GraphicsLayoutWidget()
        pics.setBackground(BACKGROUND)
        self.frame_plot = pics.addPlot()
        self.frame_plot.getViewBox().invertY(True)
        self.frame_plot.getViewBox().setAspectLocked(True)
        self.frame_image = pg.ImageItem(axisOrder="row-major")
        self.frame_plot.addItem(self.frame_image)
        self.split_line = pg.InfiniteLine(angle=0, pen=pg.mkPen("#ff4f6a", width=2, style=Qt.PenStyle.DashLine))
        self.frame_plot.addItem(self.split_line)
        self.rows_plot = pics.addPlot(title="per row: weight (orange), purity (cyan)")
        self.rows_plot.getViewBox().invertY(True)
        self.rows_plot.setYLink(self.frame_plot)
        self.rows_plot.setMaximumWidth(220)
        self.weight_curve = self.rows_plot.plot(pen=pg.mkPen("#ffa64d", width=2))
        self.purity_curve = self.rows_plot.plot(pen=pg.mkPen("#4dd2ff", width=2))
        fl.addWidget(pics, 1)
        split.addWidget(frame)
        self.residuals.setMaximumHeight(120)   # the timeline's rows get the height
        split.setSizes([420, 120, 240])
        layout.addWidget(split, 1)
        self.sync: dict = {}
        self.verdicts: dict = {}
        self._items: list = []

    def set_sync(self, sync: dict, verdicts: dict) -> None:
        self.sync, self.verdicts = sync, verdicts
        current = self.recording.currentText()
        self.recording.blockSignals(True)
        self.recording.clear()
        self.recording.addItems(sorted(sync))
        self.recording.blockSignals(False)
        if current in sync:
            self.recording.setCurrentText(current)
        self._show_recording(self.recording.currentText())

    def _row_items(self, i: int, n: int):
        """The plot items of timeline row ``i`` (made once and reused: making a pyqtgraph item is
        the expensive part of showing a recording)."""
        while len(self._items) <= i:
            k = len(self._items)
            self._items.append((
                self.timeline.plot([], [], pen=None, symbol="t", symbolSize=7, symbolBrush=LOGGED, symbolPen=None),
                self.timeline.plot([], [], pen=None, symbol="o", symbolSize=7, symbolBrush=FOUND, symbolPen=None),
                self.timeline.plot([], [], pen=None, symbol="x", symbolSize=12, symbolBrush=MISSED,
                                   symbolPen=pg.mkPen(MISSED, width=2)),
                self.residuals.plot([], [], pen=None, symbol="o", symbolSize=5, symbolBrush=pg.intColor(k, 8),
                                    symbolPen=None)))
        return self._items[i]

    def _show_recording(self, rec: str) -> None:
        cams = self.sync.get(rec, {})
        names = sorted(cams)
        self.table.setRowCount(len(names))
        for items in self._items[len(names):]:
            for item in items:
                item.setData([], [])
        for i, cam in enumerate(names):
            t = cams[cam]
            logged, found, missed, resid = self._row_items(i, len(names))
            flash = t.label >= 0
            logged.setData(t.time_s[flash], np.full(int(flash.sum()), i + 0.18))
            ok = flash & t.found
            found.setData(t.time_s[ok], np.full(int(ok.sum()), i - 0.12))
            gone = np.isin(t.label, t.missed) & flash
            missed.setData(t.time_s[gone], np.full(int(gone.sum()), float(i)))
            resid.setData(t.edge_time_s, t.edge_residual_us)
            v = self.verdicts.get(f"{rec}/{cam}")
            cells = (cam, t.status, f"{t.offset_ms:.3f}", f"{t.period_s:.7f}", f"{t.drift_ppm:+.1f}",
                     f"{t.readout_ms:.2f}", f"{t.edge_rms_us:.1f}",
                     f"{t.flashes_logged - len(t.missed)} / {t.flashes_logged}", v.overall if v else "—",
                     "; ".join(t.warnings) or "—")
            for col, text in enumerate(cells):
                item = QTableWidgetItem(text)
                item.setToolTip(text)
                item.setFlags(item.flags() & ~Qt.ItemFlag.ItemIsEditable)
                if col == 8 and v is not None:
                    item.setBackground(pg.mkColor(BADGE_COLOURS.get(v.overall, BADGE_COLOURS["none"])))
                self.table.setItem(i, col, item)
        self.timeline.getAxis("left").setTicks([[(i, c) for i, c in enumerate(names)]])
        self.timeline.setYRange(-0.6, len(names) - 0.4, padding=0)
        self.table.resizeColumnsToContents()
        # the warnings column would widen the panel past a 1366-px screen: cut it, the tooltip
        # and the report hold the whole text
        self.table.setColumnWidth(len(COLUMNS) - 1, min(self.table.columnWidth(len(COLUMNS) - 1), 320))
        self.camera.clear()
        self.camera.addItems(names)
        n = max((cams[c].flashes_logged for c in names), default=1)
        self.flash.setRange(0, max(n - 1, 0))

    def _pick_camera(self, row: int) -> None:
        item = self.table.item(row, 0)
        if item is not None:
            self.camera.setCurrentText(item.text())

    def _request(self) -> None:
        if self.recording.currentText() and self.camera.currentText():
            self.frame_requested.emit(self.recording.currentText(), self.flash.value(), self.camera.currentText())

    def show_frame(self, fv) -> None:
        self.frame_image.setImage(fv.rgb)
        h = fv.rgb.shape[0]
        rows = np.arange(h)
        self.weight_curve.setData(fv.weight, rows)
        self.purity_curve.setData(fv.purity, rows)
        if fv.split_row is not None:
            self.split_line.setValue(fv.split_row)
            self.split_line.show()
        else:
            self.split_line.hide()
        split = (f"split at row {fv.split_row:.1f} (red dashes): rows above from frame {fv.frames[0]}, below from "
                 f"frame {fv.frames[-1]}" if fv.split_row is not None else "lit one frame whole (in the blanking)")
        self.frame_caption.setText(f"{fv.recording}, flash {fv.flash}, {fv.camera}: frames {fv.frames}; {split}")
