"""The fitted tone curves (code value → linear value, one per channel, white = 1) with the samples
they were fitted to (every used patch: its code against radiance · response), and the samples'
residuals in % of white. The tone-RMS badge is the neutral patches' error against their known
reflectance (:func:`studio.calibration.pipeline.solve`)."""

from __future__ import annotations

import numpy as np
import pyqtgraph as pg

from studio.calibration.result import CameraCalibration, Thresholds
from studio.gui.calibration.style import BACKGROUND, BADGE_COLOURS, CHANNEL_COLOURS
from studio.core.transfer import tone_curve


class TonePlot(pg.GraphicsLayoutWidget):
    def __init__(self, parent=None):
        super().__init__(parent)
        self.setBackground(BACKGROUND)
        self.curve_plot = self.addPlot(row=0, col=0)
        self.curve_plot.setLabel("bottom", "code value")
        self.curve_plot.setLabel("left", "linear value")
        self.curve_plot.addLegend(offset=(10, 10), labelTextSize="8pt")
        self.residual_plot = self.addPlot(row=1, col=0)
        self.residual_plot.setLabel("bottom", "code value")
        self.residual_plot.setLabel("left", "residual", units="%")
        self.residual_plot.setXLink(self.curve_plot)
        self.ci.layout.setRowStretchFactor(0, 3)
        self.ci.layout.setRowStretchFactor(1, 2)
        for plot in (self.curve_plot, self.residual_plot):
            plot.showGrid(x=True, y=True, alpha=0.2)
        self.rms = float("nan")

    def set_calibration(self, cal: CameraCalibration | None, thresholds: Thresholds) -> None:
        self.curve_plot.clear()
        self.curve_plot.legend.clear()
        self.residual_plot.clear()
        if cal is None:
            return
        # ranges once, after every item is in (pyqtgraph re-ranges at each addition otherwise)
        for plot in (self.curve_plot, self.residual_plot):
            plot.disableAutoRange()
        try:
            self._draw(cal, thresholds)
        finally:
            for plot in (self.curve_plot, self.residual_plot):
                plot.enableAutoRange()

    def _draw(self, cal: CameraCalibration, thresholds: Thresholds) -> None:
        tone = cal.tone_curve()
        code = np.linspace(0, 1, 256)
        nominal = tone_curve("bt709")
        self.curve_plot.plot(code, nominal.decode(code), name="BT.709 (nominal)",
                             pen=pg.mkPen("#888888", width=1, style=pg.QtCore.Qt.PenStyle.DashLine))
        fitted = tone.decode(np.repeat(code[:, None], 3, axis=1))   # one curve per channel
        for c, ch in enumerate(tone.channels):
            self.curve_plot.plot(code, fitted[:, c], name=f"fitted {'RGB'[c]}: {ch.model}",
                                 pen=pg.mkPen(CHANNEL_COLOURS[c], width=2))
        s_code = np.asarray(cal.tone_samples.get("code", []), float).reshape(-1, 3)
        s_lin = np.asarray(cal.tone_samples.get("linear", []), float).reshape(-1, 3)
        res = (s_lin - tone.decode(s_code)) * 100
        for c in range(3):
            kw = {"pen": None, "symbol": "o", "symbolSize": 6, "symbolBrush": CHANNEL_COLOURS[c], "symbolPen": None}
            self.curve_plot.plot(s_code[:, c], s_lin[:, c], **kw)
            self.residual_plot.plot(s_code[:, c], res[:, c], **kw)
        self.residual_plot.addItem(pg.InfiniteLine(0, angle=0, pen=pg.mkPen("#aaaaaa")))
        for sign in (1, -1):
            for value, colour in zip(thresholds.tone_rms, (BADGE_COLOURS["pass"], BADGE_COLOURS["warn"])):
                self.residual_plot.addItem(pg.InfiniteLine(sign * value * 100, angle=0, pen=pg.mkPen(
                    colour, width=1, style=pg.QtCore.Qt.PenStyle.DashLine)))
        self.rms = float(cal.stats.get("tone_rms", np.sqrt(np.mean(res ** 2)) / 100 if res.size else np.nan))
        self.curve_plot.setTitle(f"Tone curve ({len(s_code)} samples; RMS {self.rms * 100:.2f} % of full scale)",
                                 size="9pt")
        self.residual_plot.setTitle("sample − curve (dashed: pass / warn thresholds)", size="8pt")
