"""Residual diagnostics of the used patches: ΔE histograms, normalised residuals against a Gaussian
and their QQ plot.

The ΔE histogram shows fitted and held-out ΔE2000 together: a held-out distribution far to the
right of the fitted one means the response over-fits the chart. Residuals are divided by each
channel's σ; a histogram off-centre (bias) or a QQ plot bending away from the diagonal at its
ends (heavy tails: a few bad patches) is what mrcal teaches supervisors to look for.
"""

from __future__ import annotations

import numpy as np
import pyqtgraph as pg

from studio.calibration.result import CameraCalibration, Thresholds
from studio.calibration.review import patch_grade
from studio.gui.calibration.style import BACKGROUND, BADGE_COLOURS, CHANNEL_COLOURS, CHANNELS


def normalised_residuals(cal: CameraCalibration) -> np.ndarray:
    """(n_used, 3) residuals of the used patches divided by each channel's standard deviation."""
    r = cal.patches.residual[cal.patches.used]
    sigma = r.std(axis=0)
    return r / np.where(sigma > 0, sigma, 1.0)


class ResidualPlot(pg.GraphicsLayoutWidget):
    def __init__(self, parent=None):
        super().__init__(parent)
        self.setBackground(BACKGROUND)
        self.de_plot = self.addPlot(row=0, col=0, colspan=2)
        self.de_plot.setLabel("bottom", "ΔE₀₀")
        self.de_plot.setLabel("left", "patches")
        self.de_plot.addLegend(offset=(-10, 5), labelTextSize="8pt")
        self.hist_plot = self.addPlot(row=1, col=0)
        self.hist_plot.setLabel("bottom", "residual / σ")
        self.qq_plot = self.addPlot(row=1, col=1)
        self.qq_plot.setLabel("bottom", "N(0,1) quantile")
        self.qq_plot.setLabel("left", "residual / σ")
        for plot in (self.de_plot, self.hist_plot, self.qq_plot):
            plot.showGrid(x=True, y=True, alpha=0.2)
        self.counts: dict[str, np.ndarray] = {}

    def set_calibration(self, cal: CameraCalibration | None, thresholds: Thresholds) -> None:
        for plot in (self.de_plot, self.hist_plot, self.qq_plot):
            plot.clear()
        self.de_plot.legend.clear()
        self.counts = {}
        if cal is None or not cal.patches.used.any():
            self.de_plot.setTitle("no used patches", size="9pt")
            return
        plots = (self.de_plot, self.hist_plot, self.qq_plot)
        for plot in plots:   # ranges once, after every item is in
            plot.disableAutoRange()
        try:
            self._draw(cal, thresholds)
        finally:
            for plot in plots:
                plot.enableAutoRange()

    def _draw(self, cal: CameraCalibration, thresholds: Thresholds) -> None:
        p = cal.patches
        used = p.used
        grade = patch_grade(cal, thresholds)   # ΔE on clear cameras, relative error on filtered ones
        fitted, held = grade.fitted[used] * grade.scale, grade.values[used] * grade.scale
        top = max(grade.fail_at * grade.scale * 1.2, float(np.nanmax(held)) * 1.05)
        edges = np.linspace(0, top, 31)
        for name, values, colour in (("fitted", fitted, "#8fb8ff"), ("held-out", held, "#ffb347")):
            counts, _ = np.histogram(np.clip(values, 0, top), edges)
            self.counts[name] = counts
            brush = pg.mkBrush(pg.mkColor(colour).red(), pg.mkColor(colour).green(), pg.mkColor(colour).blue(), 70)
            self.de_plot.plot(edges, counts, stepMode="center", fillLevel=0, brush=brush,
                              pen=pg.mkPen(colour, width=1.5), name=f"{name} (median {np.median(values):.2f}{grade.unit})")
        for x, colour, label in ((grade.pass_max * grade.scale, BADGE_COLOURS["pass"], "pass"),
                                 (grade.fail_at * grade.scale, BADGE_COLOURS["fail"], "outlier")):
            self.de_plot.addItem(pg.InfiniteLine(x, angle=90, label=label, labelOpts={"position": 0.9, "color": colour},
                                                 pen=pg.mkPen(colour, width=1.5, style=pg.QtCore.Qt.PenStyle.DashLine)))
        judged = "" if grade.name == "ΔE₀₀" else " (filtered camera: not judged by ΔE)"
        self.de_plot.setTitle(f"held-out {grade.name} of the {int(used.sum())} used patches{judged}", size="9pt")

        z = normalised_residuals(cal)
        bias = p.residual[used].mean(axis=0)
        sig = p.residual[used].std(axis=0)
        edges = np.linspace(-4, 4, 33)
        width = edges[1] - edges[0]
        for c in range(3):
            counts, _ = np.histogram(np.clip(z[:, c], -4, 4), edges)
            self.hist_plot.plot(edges, counts, stepMode="center", pen=pg.mkPen(CHANNEL_COLOURS[c], width=1.5))
        x = np.linspace(-4, 4, 200)
        gauss = len(z) * width * np.exp(-x ** 2 / 2) / np.sqrt(2 * np.pi)
        self.hist_plot.plot(x, gauss, pen=pg.mkPen("#dddddd", width=1.2, style=pg.QtCore.Qt.PenStyle.DashLine))
        self.hist_plot.setTitle("bias " + " ".join(f"{CHANNELS[c]} {bias[c]:+.1e}" for c in range(3))
                                + "<br>σ " + " ".join(f"{CHANNELS[c]} {sig[c]:.1e}" for c in range(3)), size="8pt")

        # normal quantiles from the standard library: importing scipy.stats here held the GUI
        # thread ≈ 0.7 s the first time a camera was shown
        from statistics import NormalDist

        n = len(z)
        q = np.array([NormalDist().inv_cdf(p) for p in (np.arange(1, n + 1) - 0.5) / n])
        for c in range(3):
            self.qq_plot.plot(q, np.sort(z[:, c]), pen=None, symbol="o", symbolSize=4,
                              symbolBrush=CHANNEL_COLOURS[c], symbolPen=None)
        lim = float(max(3.0, np.abs(q).max()))
        self.qq_plot.plot([-lim, lim], [-lim, lim], pen=pg.mkPen("#dddddd", width=1,
                                                                  style=pg.QtCore.Qt.PenStyle.DashLine))
        self.qq_plot.setTitle("QQ plot (straight = Gaussian)", size="8pt")
