"""Pixel probe: a texel's six values, the fitted parameters with their uncertainty, and the model's
reconstruction of the six values beside the measured ones (a bar chart)."""

from __future__ import annotations

import numpy as np
import pyqtgraph as pg
from PySide6.QtWidgets import QFormLayout, QLabel, QVBoxLayout, QWidget

from studio.core.chromophores import STATUS_NAMES
from studio.core.primaries import CHANNELS


class ProbeWidget(QWidget):
    """Shows one texel; call :meth:`show_texel` with the texture, the maps and the model."""

    FIELDS = ("texel", "values", "hemoglobin", "melanin", "diffuse", "specular", "residual",
              "delta", "status")

    def __init__(self, parent: QWidget | None = None):
        super().__init__(parent)
        form = QFormLayout()
        self.labels: dict[str, QLabel] = {}
        titles = {"texel": "Texel", "values": "R G B | Rf Gf Bf", "hemoglobin": "Hemoglobin",
                  "melanin": "Melanin", "diffuse": "Diffuse w_d", "specular": "Specular w_s",
                  "residual": "Residual (RMS)", "delta": "Δ hemoglobin", "status": "Status"}
        for key in self.FIELDS:
            lab = QLabel("–")
            lab.setTextInteractionFlags(lab.textInteractionFlags() | pg.QtCore.Qt.TextInteractionFlag.TextSelectableByMouse)
            form.addRow(titles[key], lab)
            self.labels[key] = lab
        self.plot = pg.PlotWidget(background="#1e1e1e")
        self.plot.setFixedHeight(150)
        self.plot.setMouseEnabled(False, False)
        self.plot.hideButtons()
        self.plot.getAxis("bottom").setTicks([list(enumerate(CHANNELS))])
        self.plot.setLabel("left", "linear value")
        self.plot.getAxis("left").enableAutoSIPrefix(False)
        colours = ["#e05050", "#50c050", "#5070e0", "#f09090", "#90e090", "#90a0f0"]
        self.bars = pg.BarGraphItem(x=np.arange(6), height=np.zeros(6), width=0.6,
                                    brushes=[pg.mkBrush(c) for c in colours])
        self.model_pts = pg.ScatterPlotItem(symbol="_", size=26, pen=pg.mkPen("#ffffff", width=3))
        self.plot.addItem(self.bars)
        self.plot.addItem(self.model_pts)
        self.plot.addLegend(offset=(-5, 5)).addItem(self.model_pts, "model fit")
        lay = QVBoxLayout(self)
        lay.addLayout(form)
        lay.addWidget(self.plot)
        lay.addStretch(1)

    def clear(self) -> None:
        for lab in self.labels.values():
            lab.setText("–")
        self.bars.setOpts(height=np.zeros(6))
        self.model_pts.setData([], [])

    def show_texel(self, row: int, col: int, pixels: np.ndarray | None, result, model) -> dict:
        """Fill the probe; returns the values shown (for scripts and tests)."""
        info: dict = {"row": row, "col": col}
        self.labels["texel"].setText(f"row {row}, column {col}")
        if pixels is not None:
            px = pixels[row, col]
            info["values"] = px
            self.labels["values"].setText("  ".join(f"{v:.4f}" for v in px[:3]) + "  |  "
                                          + "  ".join(f"{v:.4f}" for v in px[3:6]))
            self.bars.setOpts(height=np.nan_to_num(px[:6]))
        if result is None:
            return info
        m = result.maps
        hb, mel = float(m.hemoglobin[row, col]), float(m.melanin[row, col])
        sh, sm = float(m.uncertainty[row, col]), float(m.melanin_uncertainty[row, col])
        wd, ws, res = float(m.diffuse[row, col]), float(m.specular[row, col]), float(m.residual[row, col])
        status = STATUS_NAMES.get(int(m.status[row, col]), "?")
        info.update(hemoglobin=hb, melanin=mel, hemoglobin_sigma=sh, diffuse=wd, specular=ws,
                    residual=res, status=status)
        self.labels["hemoglobin"].setText(_pct(hb, sh))
        self.labels["melanin"].setText(_pct(mel, sm) + ("  (held from the reference)" if m.mode == "temporal" else ""))
        self.labels["diffuse"].setText(f"{wd:.4f}")
        self.labels["specular"].setText(f"{ws:.4f}")
        self.labels["residual"].setText(f"{res:.2e}")
        self.labels["status"].setText(status + f"   ({getattr(result, 'mode', '') or m.mode} mode)")
        if result.delta_hemoglobin is not None:
            d = float(result.delta_hemoglobin[row, col])
            rel = float(result.relative_change[row, col])
            info["delta"], info["relative_change"] = d, rel
            self.labels["delta"].setText(f"{d * 100:+.3f} % blood  ({rel * 100:+.1f} % of the reference)")
        else:
            self.labels["delta"].setText("–  (no reference frame)")
        if np.isfinite(hb) and model is not None:
            fit = model.render_lut(mel, hb, wd, ws)
            info["model_values"] = fit
            self.model_pts.setData(np.arange(6), fit)
        else:
            self.model_pts.setData([], [])
        return info


def _pct(value: float, sigma: float) -> str:
    if not np.isfinite(value):
        return "masked"
    s = f"{value * 100:.3f} %"
    if np.isfinite(sigma):
        s += f"  ± {sigma * 100:.3f}  (1σ)"
    return s
