"""ROI statistics: per map, over the texels inside the inspector's rectangle (valid ones only)."""

from __future__ import annotations

import numpy as np
from PySide6.QtWidgets import QHeaderView, QTableWidget, QTableWidgetItem

COLUMNS = ("map", "mean", "median", "std", "min", "max", "valid")


def roi_statistics(maps: dict[str, np.ndarray], rows: slice, cols: slice) -> dict[str, dict]:
    """Statistics of each map inside the ROI, NaN (masked) texels excluded."""
    out = {}
    for name, arr in maps.items():
        vals = arr[rows, cols]
        vals = vals[np.isfinite(vals)]
        total = arr[rows, cols].size
        if vals.size == 0:
            out[name] = {"valid": 0, "texels": total}
            continue
        out[name] = {"mean": float(vals.mean()), "median": float(np.median(vals)), "std": float(vals.std()),
                     "min": float(vals.min()), "max": float(vals.max()), "valid": int(vals.size), "texels": total}
    return out


class RoiTable(QTableWidget):
    """Table of :func:`roi_statistics`; values shown in each map's display unit."""

    def __init__(self, parent=None):
        super().__init__(0, len(COLUMNS), parent)
        self.setHorizontalHeaderLabels(COLUMNS)
        self.verticalHeader().hide()
        self.horizontalHeader().setSectionResizeMode(QHeaderView.ResizeMode.ResizeToContents)
        self.horizontalHeader().setStretchLastSection(True)
        self.setEditTriggers(QTableWidget.EditTrigger.NoEditTriggers)
        self.setMinimumHeight(170)
        self.stats: dict[str, dict] = {}

    def update_stats(self, stats: dict[str, dict], scales: dict[str, tuple[float, str]]) -> None:
        self.stats = stats
        self.setRowCount(len(stats))
        for r, (name, s) in enumerate(stats.items()):
            scale, unit = scales.get(name, (1.0, ""))
            cells = [f"{name.replace('_hemoglobin', ' hb')} [{unit}]" if unit else name]
            for key in COLUMNS[1:-1]:
                cells.append(f"{s[key] * scale:.4g}" if key in s else "–")
            cells.append(f"{s['valid']}/{s['texels']}")
            for c, text in enumerate(cells):
                self.setItem(r, c, QTableWidgetItem(text))
