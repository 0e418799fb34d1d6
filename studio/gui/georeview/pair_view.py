"""One stereo pair's review: baseline, relative pose, rectified vertical disparity (statistics,
histogram, map over the left image) and the board triangulated by the pair (mm)."""

from __future__ import annotations

import numpy as np
import pyqtgraph as pg
from PySide6.QtWidgets import QHBoxLayout, QVBoxLayout, QWidget

from studio.gui.calibration.style import BACKGROUND
from studio.gui.georeview.plots import GridMap, badge_html, value_label


class PairView(QWidget):
    def __init__(self, parent=None):
        super().__init__(parent)
        layout = QVBoxLayout(self)
        layout.setContentsMargins(0, 0, 0, 0)
        self.summary = value_label()
        layout.addWidget(self.summary)
        row = QHBoxLayout()
        self.hist = pg.PlotWidget(background=BACKGROUND, title="Rectified vertical disparity (px)")
        self.hist.setLabel("bottom", "y_left − y_right after rectification (px)")
        self.bars = pg.BarGraphItem(x=[0], height=[0], width=0.01, brush="#5a8cff")
        self.hist.addItem(self.bars)
        self.hist.getAxis("bottom").enableAutoSIPrefix(False)
        self.map = GridMap("|vertical disparity| RMS per cell, left image", " px", "inferno")
        row.addWidget(self.hist)
        row.addWidget(self.map)
        layout.addLayout(row, 1)

    def show_pair(self, pair, verdict, checks: dict) -> None:
        st = pair.dy_stats()
        badges = " ".join(badge_html(f"{checks[k][0]}: {verdict.text(k)}", verdict.badges.get(k, "none"))
                          for k in verdict.values)
        rv, t = pair.relative_rvec_deg, pair.relative_t_mm
        self.summary.setText(
            f"<b>pair {pair.name}</b> {badge_html(verdict.overall.upper(), verdict.overall)} — baseline "
            f"<b>{pair.baseline_mm:.3f} mm</b>, relative rotation {pair.rotation_deg:.3f}° "
            f"(rotation vector {rv[0]:+.3f} {rv[1]:+.3f} {rv[2]:+.3f}°), t {t[0]:+.2f} {t[1]:+.2f} {t[2]:+.2f} mm "
            f"(x_right = R·x_left + t); {pair.views} common views, {pair.dy.size} corners<br>"
            f"vertical disparity RMS {st['rms']:.3f} px, median |dy| {st['median']:.3f}, p95 {st['p95']:.3f}, "
            f"max {st['max']:.3f} px; triangulated board RMS {pair.triangulation_rms_mm:.3f} mm<br>{badges}")
        if pair.dy.size:
            lim = max(0.3, float(np.percentile(np.abs(pair.dy), 99)) * 1.2)
            edges = np.linspace(-lim, lim, 41)
            counts = np.histogram(np.clip(pair.dy, -lim, lim), edges)[0]
            self.bars.setOpts(x=0.5 * (edges[1:] + edges[:-1]), height=counts, width=(edges[1] - edges[0]) * 0.9)
        else:
            self.bars.setOpts(x=[0], height=[0])
        self.map.set_map(pair.dy_map, pair.size)
