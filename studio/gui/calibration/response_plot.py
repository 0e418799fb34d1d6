"""Spectral response curves with ±1σ bands, for one camera or one channel across cameras.

*This camera* draws R, G and B of the selected camera; *Compare cameras* draws one channel of
every calibrated camera (optionally only the clear or only the filtered ones), the selected camera
thicker, so a camera whose curve strays from its siblings stands out. *Normalised* divides each
curve (and its band) by the camera's peak, removing exposure and gain differences that say
nothing about the spectral shape.

The curves and bands are plot items made once and given new data per camera (``setData``); the
legend is rebuilt only when the curves it names change.
"""

from __future__ import annotations

import numpy as np
import pyqtgraph as pg
from PySide6.QtCore import QTimer
from PySide6.QtGui import QColor
from PySide6.QtWidgets import QCheckBox, QComboBox, QHBoxLayout, QLabel, QVBoxLayout, QWidget

from studio.calibration.result import CameraCalibration
from studio.gui.calibration.plot_items import ITEM, ranged_once, set_title, steady_axes
from studio.gui.calibration.style import BACKGROUND, CHANNEL_COLOURS, CHANNELS

MODES = ("This camera", "Compare cameras")
PREMADE_CURVES = 8   # the rig's cameras
LEGEND_DELAY_MS = 15
GROUPS = ("all cameras", "clear cameras", "filtered cameras")


class ResponsePlot(QWidget):
    """``deferred``: make the premade curves only as :attr:`build` is advanced, a few per step
    (see :class:`~studio.gui.calibration.residual_plot.ResidualPlot`)."""

    def __init__(self, parent=None, deferred: bool = False):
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
        steady_axes(self.plot.getPlotItem())
        self.legend = self.plot.addLegend(offset=(-10, 10), labelTextSize="8pt")
        lay = QVBoxLayout(self)
        lay.setContentsMargins(0, 0, 0, 0)
        lay.addLayout(bar)
        lay.addWidget(self.plot, 1)
        self.cals: dict[str, CameraCalibration] = {}
        self.filters: dict[str, str | None] = {}
        self.current: str | None = None
        self.curves: dict[str, pg.PlotDataItem] = {}   # drawn curves by label (for tests)
        self._bands: list[_Band] = []
        self._legend_labels: list[str] = []
        self._legend_shown: list[str] = []
        self.build = self._build()
        if not deferred:
            for _ in self.build:
                pass

    def _build(self):
        """A rig's worth of curves made ahead, with the panel (made on the first camera shown,
        they held the GUI thread 50-170 ms)."""
        while len(self._bands) < PREMADE_CURVES:
            yield
            for _ in range(4):
                self._bands.append(_Band(self.plot))
                self._bands[-1].hide()

    def set_data(self, cals: dict[str, CameraCalibration], current: str | None,
                 filters: dict[str, str | None] | None = None, legend_later: bool = True) -> None:
        """All calibrations (for comparison), the selected camera and each camera's filter.
        ``legend_later=False``: the caller rebuilds the legend (:meth:`flush_legend`) in a step
        of its own — the review panel's queue of steps; left to this plot's own timer, it fired
        in the same event-loop turn as the panel's next step and the two made one burst."""
        self.cals, self.current = cals, current
        self.filters = filters or {}
        self._legend_later = legend_later
        try:
            self.redraw()
        finally:
            self._legend_later = True

    def compare(self, channel: int, group: str = "all cameras", normalise: bool = True) -> None:
        """Switch to the comparison of one channel across cameras (drawn once, not once per
        control set)."""
        controls = (self.mode, self.channel, self.group, self.normalise)
        for w in controls:
            w.blockSignals(True)
        try:
            self.mode.setCurrentText("Compare cameras")
            self.channel.setCurrentIndex(channel)
            self.group.setCurrentText(group)
            self.normalise.setChecked(normalise)
        finally:
            for w in controls:
                w.blockSignals(False)
        self.redraw()

    def redraw(self) -> None:
        with ranged_once(self.plot):
            self._redraw()

    def _band(self, k: int) -> "_Band":
        """The ``k``-th curve with its ±1σ band, made on first use and kept (re-creating the
        items per camera was most of a 100-200 ms redraw)."""
        while len(self._bands) <= k:
            self._bands.append(_Band(self.plot))
        return self._bands[k]

    def _redraw(self) -> None:
        comparing = self.mode.currentText() == "Compare cameras"
        self.channel.setEnabled(comparing)
        self.group.setEnabled(comparing)
        norm = self.normalise.isChecked()
        left = "relative response" if norm else "response (linear value per unit radiance)"
        if getattr(self, "_left_label", None) != left:
            self._left_label = left
            self.plot.setLabel("left", left)
        shown: list[tuple[str, CameraCalibration, int, object, float]] = []   # label, cal, channel, colour, width
        if comparing:
            c = self.channel.currentIndex()
            cams = [k for k in self.cals if self._in_group(k)]
            set_title(self.plot.getPlotItem(), f"{CHANNELS[c]} channel, {self.group.currentText()}"
                      f"{' (normalised to each peak)' if norm else ''}", "10pt")
            for n, cam in enumerate(cams):
                shown.append((cam, self.cals[cam], c, pg.intColor(n, hues=max(len(cams), 1), sat=200),
                              3 if cam == self.current else 1.3))
        elif self.current in self.cals:
            cal = self.cals[self.current]
            set_title(self.plot.getPlotItem(), f"{self.current}: spectral response ±1σ (α = {cal.alpha:g}, {cal.method})",
                      "10pt")
            shown = [(CHANNELS[c], cal, c, pg.mkColor(CHANNEL_COLOURS[c]), 2) for c in range(3)]
        else:
            set_title(self.plot.getPlotItem(), "", "10pt")
        for k, (label, cal, c, colour, width) in enumerate(shown):
            self._band(k).show(cal, c, colour, width, norm, comparing, self.bands.isChecked())
        for band in self._bands[len(shown):]:
            band.hide()
        self.curves = {label: self._bands[k].curve for k, (label, *_rest) in enumerate(shown)}
        labels = [label for label, *_rest in shown]
        if labels != self._legend_labels:   # the legend is rebuilt only when what it names changes,
            self._legend_labels = labels    # in a step of its own (rows of text: 20-40 ms)
            if getattr(self, "_legend_later", True):
                QTimer.singleShot(LEGEND_DELAY_MS, self, lambda curves=dict(self.curves): self._legend(curves))

    def flush_legend(self) -> None:
        """Rebuild the legend now if a redraw left it to a later step (the report, before its
        picture is taken)."""
        if self._legend_shown != self._legend_labels:
            self._legend(dict(self.curves))

    def _legend(self, curves: dict) -> None:
        if list(curves) != self._legend_labels or self._legend_shown == self._legend_labels:
            return   # a newer redraw names other curves (its own rebuild follows), or done already
        self._legend_shown = list(self._legend_labels)
        self.legend.clear()
        for label, curve in curves.items():
            self.legend.addItem(curve, label)

    def _in_group(self, cam: str) -> bool:
        group = self.group.currentText()
        filtered = bool(self.filters.get(cam))
        return group == "all cameras" or (group == "filtered cameras") == filtered


class _Band:
    """One response curve and its ±1σ band (two invisible bounds and the fill between them)."""

    def __init__(self, plot):
        self.upper = pg.PlotDataItem(pen=pg.mkPen(None), **ITEM)
        self.lower = pg.PlotDataItem(pen=pg.mkPen(None), **ITEM)
        self.fill = pg.FillBetweenItem(self.upper, self.lower)
        self.curve = pg.PlotDataItem(**ITEM)
        for item in (self.upper, self.lower, self.fill, self.curve):
            plot.addItem(item)
        self._style = None

    def show(self, cal: CameraCalibration, c: int, colour, width: float, norm: bool, per_channel: bool,
             bands: bool) -> None:
        wl = cal.wavelengths
        peak = float(np.nanmax(cal.curves[:, c] if per_channel else cal.curves)) if norm else 1.0
        peak = peak if peak > 0 else 1.0
        y, s = cal.curves[:, c] / peak, cal.uncertainty[:, c] / peak
        style = (QColor(colour).name(), width)
        if style != self._style:   # pens and brushes only when they change
            self._style = style
            fill = QColor(colour)
            fill.setAlpha(60)
            self.fill.setBrush(pg.mkBrush(fill))
            self.curve.setPen(pg.mkPen(colour, width=width))
        self.curve.setData(wl, y)
        if bands:
            self.upper.setData(wl, y + s)
            self.lower.setData(wl, np.maximum(y - s, 0))
        for item, on in ((self.curve, True), (self.upper, bands), (self.lower, bands), (self.fill, bands)):
            item.setVisible(on)

    def hide(self) -> None:
        for item in (self.upper, self.lower, self.fill, self.curve):
            item.setVisible(False)
