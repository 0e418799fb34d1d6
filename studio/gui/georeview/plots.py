"""Small pyqtgraph building blocks of the geometry review: grid maps with "no data" cells,
histogram + QQ pairs, badge labels. Everything here draws arrays made in the engine."""

from __future__ import annotations

import numpy as np
import pyqtgraph as pg
from PySide6.QtWidgets import QLabel

from studio.gui.calibration.style import BACKGROUND, BADGE_COLOURS

#: the colour of a grid cell without data (mrcal's "insufficient data")
NO_DATA = (70, 70, 70, 255)


def badge_html(text: str, badge: str) -> str:
    colour = BADGE_COLOURS.get(badge, BADGE_COLOURS["none"])
    return f"<span style='background:{colour};color:white;padding:1px 5px'>&nbsp;{text}&nbsp;</span>"


def grid_rgba(values: np.ndarray, vmax: float, cmap: str = "viridis") -> np.ndarray:
    """(rows, cols) → (rows, cols, 4) uint8: the colour map over 0…vmax, NaN cells :data:`NO_DATA`."""
    v = np.asarray(values, float)
    lut = pg.colormap.get(cmap).getLookupTable(0.0, 1.0, 256, alpha=True)
    idx = np.clip(np.nan_to_num(v / max(vmax, 1e-12), nan=0.0) * 255, 0, 255).astype(int)
    rgba = lut[idx].astype(np.uint8)
    rgba[~np.isfinite(v)] = NO_DATA
    return rgba


class GridMap(pg.PlotWidget):
    """A (rows, cols) map stretched over an image of ``size`` px, with a colour bar's range in the
    title and the no-data cells grey."""

    def __init__(self, title: str, unit: str, cmap: str = "viridis", parent=None):
        super().__init__(parent, background=BACKGROUND)
        self.base_title, self.unit, self.cmap = title, unit, cmap
        self.image = pg.ImageItem(axisOrder="row-major")
        self.addItem(self.image)
        self.getViewBox().invertY(True)
        self.getViewBox().setAspectLocked(True)
        self.setLabel("bottom", "x (px)")
        self.setLabel("left", "y (px)")
        self.setTitle(title)
        self.values = None

    def set_map(self, values: np.ndarray, size: tuple[int, int], vmax: float | None = None,
                note: str = "") -> None:
        self.values = np.asarray(values, float)
        finite = self.values[np.isfinite(self.values)]
        top = float(vmax if vmax is not None else (finite.max() if finite.size else 1.0)) or 1.0
        self.image.setImage(grid_rgba(self.values, top, self.cmap))
        w, h = size
        self.image.setRect(pg.QtCore.QRectF(-0.5, -0.5, w, h))
        empty = int(np.sum(~np.isfinite(self.values)))
        extra = f"; {empty} of {self.values.size} cells no data (grey)" if empty else ""
        self.setTitle(f"{self.base_title}<br><small>0 … {top:.3g}{self.unit}{extra}{note}</small>")


class HistQQ(pg.GraphicsLayoutWidget):
    """A histogram of normalised residuals against N(0, 1) and its QQ plot."""

    def __init__(self, parent=None):
        super().__init__(parent)
        self.setBackground(BACKGROUND)
        self.hist = self.addPlot(title="Normalised residuals (x and y) vs N(0, 1)")
        self.hist.setLabel("bottom", "residual / σ")
        self.bars = pg.BarGraphItem(x=[0], height=[0], width=0.25, brush="#5a8cff")
        self.hist.addItem(self.bars)
        self.gauss = self.hist.plot(pen=pg.mkPen("#ffcc66", width=2))
        self.qq = self.addPlot(title="QQ plot (straight line: Gaussian residuals)")
        self.qq.setLabel("bottom", "normal quantile")
        self.qq.setLabel("left", "residual / σ")
        self.qq_points = self.qq.plot(pen=None, symbol="o", symbolSize=3, symbolBrush="#5a8cff", symbolPen=None)
        self.qq_line = self.qq.plot(pen=pg.mkPen("#ffcc66", width=1, style=pg.QtCore.Qt.PenStyle.DashLine))

    def set_plot(self, rp) -> None:
        from studio.app.review_plots import Z_EDGES

        centres = 0.5 * (Z_EDGES[1:] + Z_EDGES[:-1])
        self.bars.setOpts(x=centres, height=rp.z_counts, width=(Z_EDGES[1] - Z_EDGES[0]) * 0.9)
        self.gauss.setData(rp.gauss_x, rp.gauss_y)
        self.qq_points.setData(rp.quantiles, rp.z_sorted)
        lim = float(max(3.0, np.abs(rp.quantiles).max())) if rp.quantiles.size else 3.0
        self.qq_line.setData([-lim, lim], [-lim, lim])


def value_label() -> QLabel:
    label = QLabel("—")
    label.setWordWrap(True)
    label.setTextFormat(pg.QtCore.Qt.TextFormat.RichText)
    return label
