"""ROI time curves: Δhemoglobin % per flash with ±1σ bands, one colour per ROI, one line style per
take (solid: the left take, dashed: the right), and a draggable cursor at the current flash.

Binds only: the curves come from :meth:`studio.app.take_view.TakeView.roi_curve` (joint ROI
estimates, computed on engine workers); this widget draws arrays.
"""

from __future__ import annotations

import numpy as np
import pyqtgraph as pg
from PySide6.QtCore import QPointF, Qt, Signal
from PySide6.QtGui import QPolygonF
from PySide6.QtWidgets import QGraphicsPolygonItem, QVBoxLayout, QWidget

__all__ = ["ROI_COLOURS", "TimeCurves"]

#: ROI colours (Okabe & Ito 2008 colour-blind-safe palette)
ROI_COLOURS = ["#56B4E9", "#E69F00", "#009E73", "#F0E442", "#CC79A7", "#D55E00", "#0072B2"]


class TimeCurves(QWidget):
    """The plot; ``seek_requested(flash)`` when the user drags the cursor."""

    seek_requested = Signal(int)

    def __init__(self, parent: QWidget | None = None):
        super().__init__(parent)
        self.plot = pg.PlotWidget(background="#1e1e1e")
        self.plot.setLabel("left", "Δ hemoglobin", units="%")
        self.plot.setLabel("bottom", "flash")
        self.plot.showGrid(x=True, y=True, alpha=0.15)
        self.plot.addLine(y=0.0, pen=pg.mkPen("#777777", width=1))
        self.legend = self.plot.addLegend(offset=(8, 8), labelTextSize="9pt")
        self.cursor = pg.InfiniteLine(pos=0, angle=90, movable=True, pen=pg.mkPen("#ffffff", width=1.5))
        self.plot.addItem(self.cursor)
        self.cursor.sigPositionChangeFinished.connect(lambda line: self.seek_requested.emit(int(round(line.value()))))
        self._items: dict[tuple[str, str], list] = {}
        lay = QVBoxLayout(self)
        lay.setContentsMargins(0, 0, 0, 0)
        lay.addWidget(self.plot)

    def set_cursor(self, flash: int) -> None:
        self.cursor.setValue(flash)

    def clear_curves(self) -> None:
        for items in self._items.values():
            for it in items:
                self.plot.removeItem(it)
        self._items.clear()
        self.legend.clear()

    def set_curve(self, roi: str, side: str, colour: str, curve: dict, label: str) -> None:
        """Draw (or replace) ROI ``roi``'s curve for ``side`` (``"a"`` solid, ``"b"`` dashed) from a
        :meth:`TakeView.roi_curve` dict (relative change and its 1σ, fractions → %)."""
        self.remove_curve(roi, side)
        x = np.asarray(curve["flashes"], float)
        y = 100.0 * np.asarray(curve["relative_change"], float)
        s = 100.0 * np.asarray(curve["relative_change_sigma"], float)
        style = Qt.PenStyle.SolidLine if side == "a" else Qt.PenStyle.DashLine
        colour_q = pg.mkColor(colour)
        band_colour = pg.mkColor(colour)
        band_colour.setAlpha(55)
        # the ±1σ band as one polygon item: pyqtgraph's FillBetweenItem rebuilds two curves' paths
        # and their union on the GUI thread (≈ 25 ms per band here)
        ok = np.isfinite(y) & np.isfinite(s)
        poly = QPolygonF([QPointF(a, b) for a, b in zip(np.r_[x[ok], x[ok][::-1]], np.r_[(y - s)[ok], (y + s)[ok][::-1]])])
        band = QGraphicsPolygonItem(poly)
        band.setBrush(pg.mkBrush(band_colour))
        band.setPen(pg.mkPen(None))
        line = pg.PlotDataItem(x, y, pen=pg.mkPen(colour_q, width=2, style=style), symbol="o", symbolSize=5,
                               symbolBrush=colour_q, symbolPen=None, name=label)
        for it in (band, line):
            self.plot.addItem(it)
        self._items[(roi, side)] = [band, line]

    def remove_curve(self, roi: str, side: str) -> None:
        for it in self._items.pop((roi, side), []):
            if isinstance(it, pg.PlotDataItem) and it.name():
                self.legend.removeItem(it)
            self.plot.removeItem(it)

    def curve_keys(self) -> list[tuple[str, str]]:
        return sorted(self._items)
