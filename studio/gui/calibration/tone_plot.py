"""The fitted tone curves (code value → linear value, one per channel, white = 1) with the samples
they were fitted to (every used patch: its code against radiance · response), and the samples'
residuals in % of white. The tone-RMS badge is the neutral patches' error against their known
reflectance (:func:`studio.calibration.pipeline.solve`).

The plot items are made once; showing a calibration hands them the arrays of
:class:`studio.app.review_plots.ToneArrays` (computed in the engine) — creating pyqtgraph items
per camera held the GUI thread 100-180 ms."""

from __future__ import annotations

import pyqtgraph as pg

from studio.app.review_plots import ToneArrays, tone_arrays
from studio.calibration.result import CameraCalibration, Thresholds
from studio.gui.calibration.plot_items import ITEM, ranged_once, set_legend_text, set_title, steady_axes
from studio.gui.calibration.style import BACKGROUND, BADGE_COLOURS, CHANNEL_COLOURS

_DASH = pg.QtCore.Qt.PenStyle.DashLine


class TonePlot(pg.GraphicsLayoutWidget):
    """``deferred``: make the plots only as :attr:`build` is advanced, one per step (see
    :class:`~studio.gui.calibration.residual_plot.ResidualPlot`)."""

    def __init__(self, parent=None, deferred: bool = False):
        super().__init__(parent)
        self.setBackground(BACKGROUND)
        self.rms = float("nan")
        self.build = self._build()
        if not deferred:
            for _ in self.build:
                pass

    def _build(self):
        self.curve_plot = self.addPlot(row=0, col=0)
        self.curve_plot.setLabel("bottom", "code value")
        self.curve_plot.setLabel("left", "linear value")
        self.legend = self.curve_plot.addLegend(offset=(10, 10), labelTextSize="8pt")
        yield   # a plot with its axes, then its legend's rows (each re-lays the legend out): a step each
        self.nominal = self.curve_plot.plot(name="BT.709 (nominal)", pen=pg.mkPen("#888888", width=1, style=_DASH), **ITEM)
        self.fitted = [self.curve_plot.plot(name=f"fitted {'RGB'[c]}", pen=pg.mkPen(CHANNEL_COLOURS[c], width=2), **ITEM)
                       for c in range(3)]
        kw = [{"pen": None, "symbol": "o", "symbolSize": 6, "symbolBrush": CHANNEL_COLOURS[c], "symbolPen": None, **ITEM}
              for c in range(3)]
        yield
        self.samples = [self.curve_plot.plot(**kw[c]) for c in range(3)]
        yield
        self.residual_plot = self.addPlot(row=1, col=0)
        self.residual_plot.setLabel("bottom", "code value")
        self.residual_plot.setLabel("left", "residual", units="%")
        self.residual_plot.setXLink(self.curve_plot)
        self.ci.layout.setRowStretchFactor(0, 3)
        self.ci.layout.setRowStretchFactor(1, 2)
        for plot in (self.curve_plot, self.residual_plot):
            plot.showGrid(x=True, y=True, alpha=0.2)
        steady_axes(self.curve_plot, self.residual_plot)
        self.sample_residuals = [self.residual_plot.plot(**kw[c]) for c in range(3)]
        self.residual_plot.addItem(pg.InfiniteLine(0, angle=0, pen=pg.mkPen("#aaaaaa")))
        self.threshold_lines = [pg.InfiniteLine(0, angle=0, pen=pg.mkPen(colour, width=1, style=_DASH))
                                for _sign in (1, -1) for colour in (BADGE_COLOURS["pass"], BADGE_COLOURS["warn"])]
        for line in self.threshold_lines:
            self.residual_plot.addItem(line)
        set_title(self.residual_plot, "sample − curve (dashed: pass / warn thresholds)", "8pt")

    def set_calibration(self, cal: CameraCalibration | None, thresholds: Thresholds,
                        arrays: ToneArrays | None = None) -> None:
        """Show ``cal`` (None: nothing). ``arrays``: its :class:`ToneArrays` if the engine made
        them (else computed here)."""
        for stage in self.stages(cal, thresholds, arrays):
            stage()

    def stages(self, cal: CameraCalibration | None, thresholds: Thresholds, arrays: ToneArrays | None = None):
        """:meth:`set_calibration` in steps for separate event-loop turns (the curves, then the
        samples): each with its repaint stays well inside the GUI heartbeat's 50 ms."""
        if cal is None:
            return [self._clear]
        a = arrays if arrays is not None else tone_arrays(cal)
        return [lambda: self._curves(a), lambda: self._samples(a, thresholds)]

    def _clear(self) -> None:
        for item in (self.nominal, *self.fitted, *self.samples, *self.sample_residuals):
            item.setData([], [])
        set_title(self.curve_plot, "", "9pt")

    def _curves(self, a: ToneArrays) -> None:
        with ranged_once(self.curve_plot):
            self.nominal.setData(a.code, a.nominal)
            for c in range(3):
                self.fitted[c].setData(a.code, a.fitted[:, c])
                set_legend_text(self.legend, self.fitted[c], f"fitted {'RGB'[c]}: {a.models[c] if c < len(a.models) else '?'}")
            for c in range(3):   # the previous camera's samples go now: they would stretch the range
                self.samples[c].setData([], [])
                self.sample_residuals[c].setData([], [])
        self.rms = a.rms
        set_title(self.curve_plot, f"Tone curve ({len(a.sample_code)} samples; RMS {self.rms * 100:.2f} % of full scale)",
                  "9pt")

    def _samples(self, a: ToneArrays, thresholds: Thresholds) -> None:
        with ranged_once(self.curve_plot, self.residual_plot):
            for c in range(3):
                self.samples[c].setData(a.sample_code[:, c], a.sample_linear[:, c])
                self.sample_residuals[c].setData(a.sample_code[:, c], a.residual_pct[:, c])
            values = [sign * v * 100 for sign in (1, -1) for v in thresholds.tone_rms]
            for line, v in zip(self.threshold_lines, values):
                line.setValue(v)
