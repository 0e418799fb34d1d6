"""Summary statistics of a calibration beside its baselines (plain Tikhonov, pseudo-inverse…),
the chart detections and the provenance, as the pipeline stored them."""

from __future__ import annotations

import json

from PySide6.QtWidgets import (QHeaderView, QLabel, QTableWidget, QTableWidgetItem, QVBoxLayout,
                               QWidget)

from studio.calibration.result import CameraCalibration


LABELS = {"heldout_median_de": "held-out ΔE₀₀ median", "heldout_p95_de": "held-out ΔE₀₀ p95",
          "median_de": "fitted ΔE₀₀ median", "tone_rms": "tone-curve RMS", "rms": "RMS (linear value)",
          "response_uncertainty": "response σ / peak (where it sees)", "patches_used": "patches used",
          "heldout_max_de": "held-out ΔE₀₀ max", "heldout_rel_median": "held-out relative error, median",
          "heldout_rel_p95": "held-out relative error, p95", "heldout_rms": "held-out RMS (linear value)",
          "colourimetric": "colourimetric (ΔE judged)"}


def label(key: str) -> str:
    """A statistic's name as a supervisor reads it (unknown keys as stored)."""
    return LABELS.get(key, key.replace("_", " "))


def format_value(key: str, value) -> str:
    if not isinstance(value, (int, float)):
        return str(value)
    if key in ("tone_rms", "response_uncertainty", "heldout_rel_median", "heldout_rel_p95"):
        return f"{value * 100:.2f} %"
    if key == "colourimetric":
        return "yes" if value else "no (filtered)"
    if float(value).is_integer() and abs(value) >= 1:
        return f"{int(value)}"
    return f"{value:.3g}" if abs(value) < 1e-2 else f"{value:.3f}"


def detections_text(cal: CameraCalibration) -> str:
    parts = []
    for chart, d in cal.detections.items():
        cost = d.get("cost")
        parts.append(f"{chart}: {d.get('method', '?')}" + (f" (cost {cost:.3g})" if isinstance(cost, (int, float)) else ""))
    return "; ".join(parts) or "none"


class StatsView(QWidget):
    def __init__(self, parent=None):
        super().__init__(parent)
        self.table = QTableWidget(0, 1)
        self.table.verticalHeader().setDefaultSectionSize(21)
        self.table.setEditTriggers(QTableWidget.EditTrigger.NoEditTriggers)
        self.table.horizontalHeader().setSectionResizeMode(QHeaderView.ResizeMode.ResizeToContents)
        self.table.horizontalHeader().setStretchLastSection(True)
        self.info = QLabel("")
        self.info.setWordWrap(True)
        lay = QVBoxLayout(self)
        lay.setContentsMargins(0, 0, 0, 0)
        lay.addWidget(QLabel("This fit beside the baselines the pipeline ran"))
        lay.addWidget(self.table, 1)
        lay.addWidget(self.info)

    def set_calibration(self, cal: CameraCalibration | None) -> None:
        if cal is None:
            self.table.setRowCount(0)
            self.info.setText("")
            return
        methods = list(cal.baselines)
        keys = list(dict.fromkeys([*cal.stats, *[k for b in cal.baselines.values() for k in b]]))
        self.table.setColumnCount(1 + len(methods))
        self.table.setHorizontalHeaderLabels([cal.method, *methods])
        self.table.setRowCount(len(keys))
        self.table.setVerticalHeaderLabels([label(k) for k in keys])
        for r, key in enumerate(keys):
            for c, source in enumerate([cal.stats, *[cal.baselines[m] for m in methods]]):
                self.table.setItem(r, c, QTableWidgetItem(format_value(key, source[key]) if key in source else "—"))
        # the panel shows the short facts; long arrays (the light's spectrum, the fit's history)
        # are in the report and the file
        short = {k: v for k, v in cal.provenance.items() if k not in ("light", "tone_fit", "estimate")}
        prov = json.dumps(short, ensure_ascii=False)
        self.info.setText(f"<b>Detections</b>: {detections_text(cal)}<br><b>Excluded by supervisor</b>: "
                          f"{', '.join(cal.excluded) or 'none'}<br><b>Provenance</b>: "
                          f"<span style='font-size:8pt'>{prov[:600]}{'…' if len(prov) > 600 else ''}</span>")
