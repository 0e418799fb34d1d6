"""Spectral response curves with ±1σ bands, for one camera or one channel across cameras.

*This camera* draws R, G and B of the selected camera; *Compare cameras* draws one channel of
every calibrated camera (optionally only the clear or only the filtered ones), the selected camera
thicker, so a camera whose curve strays from its siblings stands out. *Normalised* divides each
curve (and its band) by the camera's peak, removing exposure and gain differences that say
nothing about the spectral shape.
"""

from __future__ import annotations

import numpy as np
import pyqtgraph as pg
from PySide6.QtGui import QColor
from PySide6.QtWidgets import QCheckBox, QComboBox, QHBoxLayout, QLabel, QVBoxLayout, QWidget

from studio.calibration.result import CameraCalibration
from studio.gui.calibration.style import BACKGROUND, CHANNEL_COLOURS, CHANNELS

MODES = ("This camera", "Compare cameras")
GROUPS = ("all cameras", "clear cameras", "filtered cameras")


class ResponsePlot(QWidget):
    def __init__(self, parent=None):
        super().__init__(parent)
        self.mode = QComboBox()
        self.mode.addItems(MODES)
        self.channel = QComboBox()
        self.channel.addItems([f"{c} channel" for c in CHANNELS])
        self.group = QComboBox()
        self.group.addItems(GROUPS)
        self.normalise = QCheckBox("Normalised")
        self.bands = QCheckBox("±1σ")
        self.bands.setChecked(True)
        for w in (self.mode, self.channel, self.group):
            w.currentIndexChanged.connect(self.redraw)
        for w in (self.normalise, self.bands):
            w.toggled.connect(self.redraw)
        bar = QHBoxLayout()
        bar.addWidget(QLabel("Response"))
        for w in (self.mode, self.channel, self.group, self.normalise, self.bands):
            bar.addWidget(w)
        bar.addStretch(1)
        self.plot = pg.PlotWidget(background=BACKGROUND)
        self.plot.setLabel("bottom", "wavelength", units="nm")
        self.plot.showGrid(x=True, y=True, alpha=0.2)
        self.legend = self.plot.addLegend(offset=(-10, 10), labelTextSize="8pt")
        lay = QVBoxLayout(self)
        lay.setContentsMargins(0, 0, 0, 0)
        lay.addLayout(bar)
        lay.addWidget(self.plot, 1)
        self.cals: dict[str, CameraCalibration] = {}
        self.filters: dict[str, str | None] = {}
        self.current: str | None = None
        self.curves: dict[str, pg.PlotDataItem] = {}   # drawn curves by label (for tests)

    def set_data(self, cals: dict[str, CameraCalibration], current: str | None,
                 filters: dict[str, str | None] | None = None) -> None:
        """All calibrations (for comparison), the selected camera and each camera's filter."""
        self.cals, self.current = cals, current
        self.filters = filters or {}
        self.redraw()

    def compare(self, channel: int, group: str = "all cameras", normalise: bool = True) -> None:
        """Switch to the comparison of one channel across cameras."""
        self.mode.setCurrentText("Compare cameras")
        self.channel.setCurrentIndex(channel)
        self.group.setCurrentText(group)
        self.normalise.setChecked(normalise)
        self.redraw()

    def redraw(self) -> None:
        self.plot.disableAutoRange()   # ranges once, after every curve is in
        try:
            self._redraw()
        finally:
            self.plot.enableAutoRange()

    def _redraw(self) -> None:
        self.plot.clear()
        self.legend.clear()
        self.curves = {}
        comparing = self.mode.currentText() == "Compare cameras"
        self.channel.setEnabled(comparing)
        self.group.setEnabled(comparing)
        norm = self.normalise.isChecked()
        self.plot.setLabel("left", "relative response" if norm else "response (linear value per unit radiance)")
        if comparing:
            c = self.channel.currentIndex()
            cams = [k for k in self.cals if self._in_group(k)]
            self.plot.setTitle(f"{CHANNELS[c]} channel, {self.group.currentText()}"
                               f"{' (normalised to each peak)' if norm else ''}", size="10pt")
            for n, cam in enumerate(cams):
                cal = self.cals[cam]
                colour = pg.intColor(n, hues=max(len(cams), 1), sat=200)
                width = 3 if cam == self.current else 1.3
                self._curve(cal, c, colour, width, cam, norm)
        elif self.current in self.cals:
            cal = self.cals[self.current]
            self.plot.setTitle(f"{self.current}: spectral response ±1σ (α = {cal.alpha:g}, {cal.method})",
                               size="10pt")
            for c in range(3):
                self._curve(cal, c, pg.mkColor(CHANNEL_COLOURS[c]), 2, CHANNELS[c], norm)

    def _in_group(self, cam: str) -> bool:
        group = self.group.currentText()
        filtered = bool(self.filters.get(cam))
        return group == "all cameras" or (group == "filtered cameras") == filtered

    def _curve(self, cal: CameraCalibration, c: int, colour, width: float, label: str, norm: bool) -> None:
        wl = cal.wavelengths
        peak = float(np.nanmax(cal.curves)) if norm else 1.0
        if norm and self.mode.currentText() == "Compare cameras":
            peak = float(np.nanmax(cal.curves[:, c]))
        peak = peak if peak > 0 else 1.0
        y, s = cal.curves[:, c] / peak, cal.uncertainty[:, c] / peak
        if self.bands.isChecked():
            fill = QColor(colour)
            fill.setAlpha(60)
            upper = pg.PlotDataItem(wl, y + s, pen=pg.mkPen(None))
            lower = pg.PlotDataItem(wl, np.maximum(y - s, 0), pen=pg.mkPen(None))
            self.plot.addItem(upper)
            self.plot.addItem(lower)
            self.plot.addItem(pg.FillBetweenItem(upper, lower, brush=pg.mkBrush(fill)))
        item = self.plot.plot(wl, y, pen=pg.mkPen(colour, width=width), name=label)
        self.curves[label] = item

