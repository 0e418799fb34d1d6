"""Residual diagnostics of the used patches: ΔE histograms, normalised residuals against a Gaussian
and their QQ plot.

The ΔE histogram shows fitted and held-out ΔE2000 together: a held-out distribution far to the
right of the fitted one means the response over-fits the chart. Residuals are divided by each
channel's σ; a histogram off-centre (bias) or a QQ plot bending away from the diagonal at its
ends (heavy tails: a few bad patches) is what mrcal teaches supervisors to look for.

The plot items are made once and given new arrays per calibration
(:class:`studio.app.review_plots.ResidualArrays`, computed in the engine; the threshold-dependent
grade histogram here, a few numpy calls).
"""

from __future__ import annotations

import numpy as np
import pyqtgraph as pg

from studio.app.review_plots import Z_EDGES, ResidualArrays, grade_histogram, residual_arrays
from studio.calibration.result import CameraCalibration, Thresholds
from studio.gui.calibration.plot_items import ITEM, ranged_once, set_legend_text, set_title, steady_axes
from studio.gui.calibration.style import BACKGROUND, BADGE_COLOURS, CHANNEL_COLOURS, CHANNELS

__all__ = ["ResidualPlot"]

_DASH = pg.QtCore.Qt.PenStyle.DashLine
_GRADE_COLOURS = {"fitted": "#8fb8ff", "held-out": "#ffb347"}


class ResidualPlot(pg.GraphicsLayoutWidget):
    """``deferred``: make the plots only as :attr:`build` is advanced, one plot per step (the
    report makes its copy so, one step per event-loop turn: whole, it is 50 ms of GUI thread)."""

    def __init__(self, parent=None, deferred: bool = False):
        super().__init__(parent)
        self.setBackground(BACKGROUND)
        self.counts: dict[str, np.ndarray] = {}
        self.build = self._build()
        if not deferred:
            for _ in self.build:
                pass

    def _build(self):
        self.de_plot = self.addPlot(row=0, col=0, colspan=2)
        self.de_plot.setLabel("bottom", "ΔE₀₀")
        self.de_plot.setLabel("left", "patches")
        self.legend = self.de_plot.addLegend(offset=(-10, 5), labelTextSize="8pt")
        yield   # a plot with its axes, then its named items (legend rows), then its lines: a step each
        self.grade_items = {}
        for name, colour in _GRADE_COLOURS.items():
            c = pg.mkColor(colour)
            self.grade_items[name] = self.de_plot.plot([0, 1], [0], stepMode="center", fillLevel=0, name=name, **ITEM,
                                                       brush=pg.mkBrush(c.red(), c.green(), c.blue(), 70),
                                                       pen=pg.mkPen(colour, width=1.5))
        yield
        self.grade_lines = {}
        for label, colour in (("pass", BADGE_COLOURS["pass"]), ("outlier", BADGE_COLOURS["fail"])):
            line = pg.InfiniteLine(0, angle=90, label=label, labelOpts={"position": 0.9, "color": colour},
                                   pen=pg.mkPen(colour, width=1.5, style=_DASH))
            self.de_plot.addItem(line)
            self.grade_lines[label] = line
        yield
        self.hist_plot = self.addPlot(row=1, col=0)
        self.hist_plot.setLabel("bottom", "residual / σ")
        self.z_items = [self.hist_plot.plot([0, 1], [0], stepMode="center", pen=pg.mkPen(CHANNEL_COLOURS[c], width=1.5), **ITEM)
                        for c in range(3)]
        self.gauss = self.hist_plot.plot(pen=pg.mkPen("#dddddd", width=1.2, style=_DASH), **ITEM)
        yield
        self.qq_plot = self.addPlot(row=1, col=1)
        self.qq_plot.setLabel("bottom", "N(0,1) quantile")
        self.qq_plot.setLabel("left", "residual / σ")
        self.qq_items = [self.qq_plot.plot(pen=None, symbol="o", symbolSize=4, symbolBrush=CHANNEL_COLOURS[c],
                                           symbolPen=None, **ITEM) for c in range(3)]
        self.diagonal = self.qq_plot.plot(pen=pg.mkPen("#dddddd", width=1, style=_DASH), **ITEM)
        set_title(self.qq_plot, "QQ plot (straight = Gaussian)", "8pt")
        for plot in (self.de_plot, self.hist_plot, self.qq_plot):
            plot.showGrid(x=True, y=True, alpha=0.2)
        steady_axes(self.de_plot, self.hist_plot, self.qq_plot)

    def _clear(self) -> None:
        for item in (*self.grade_items.values(), *self.z_items):   # step plots: one more x than y
            item.setData([0, 1], [0])
        for item in (*self.qq_items, self.gauss, self.diagonal):
            item.setData([], [])
        set_title(self.hist_plot, "", "8pt")

    def set_calibration(self, cal: CameraCalibration | None, thresholds: Thresholds,
                        arrays: ResidualArrays | None = None) -> None:
        """Show ``cal`` (None: nothing). ``arrays``: its :class:`ResidualArrays` if the engine
        made them (else computed here)."""
        for stage in self.stages(cal, thresholds, arrays):
            stage()

    def stages(self, cal: CameraCalibration | None, thresholds: Thresholds, arrays: ResidualArrays | None = None):
        """:meth:`set_calibration` in steps for separate event-loop turns (the grade histogram,
        then the residuals' histogram and QQ plot)."""
        self.counts = {}
        grade = grade_histogram(cal, thresholds) if cal is not None else None
        a = arrays if arrays is not None else (residual_arrays(cal) if cal is not None else None)
        if grade is None or a is None:
            return [self._none]
        return [lambda: self._grades(grade), lambda: self._residuals(a)]

    def _none(self) -> None:
        self._clear()
        set_title(self.de_plot, "no used patches", "9pt")

    def _grades(self, grade) -> None:
        with ranged_once(self.de_plot):
            for name, item in self.grade_items.items():
                self.counts[name] = grade.counts[name]
                item.setData(grade.edges, grade.counts[name])
                set_legend_text(self.legend, item, f"{name} (median {grade.medians[name]:.2f}{grade.unit})")
            self.grade_lines["pass"].setValue(grade.pass_at)
            self.grade_lines["outlier"].setValue(grade.outlier_at)
        judged = "" if grade.name == "ΔE₀₀" else " (filtered camera: not judged by ΔE)"
        set_title(self.de_plot, f"held-out {grade.name} of the {grade.used} used patches{judged}", "9pt")

    def _residuals(self, a: ResidualArrays) -> None:
        with ranged_once(self.hist_plot, self.qq_plot):
            for c in range(3):
                self.z_items[c].setData(Z_EDGES, a.z_counts[c])
                self.qq_items[c].setData(a.quantiles, a.z_sorted[:, c])
            self.gauss.setData(a.gauss_x, a.gauss_y)
            lim = a.qq_limit
            self.diagonal.setData([-lim, lim], [-lim, lim])
        set_title(self.hist_plot, "bias " + " ".join(f"{CHANNELS[c]} {a.bias[c]:+.1e}" for c in range(3))
                  + "<br>σ " + " ".join(f"{CHANNELS[c]} {a.sigma[c]:.1e}" for c in range(3)), "8pt")
