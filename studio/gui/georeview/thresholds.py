"""The geometry & sync thresholds: every check of :data:`GEO_CHECKS` as an editable pass/warn
pair (display units), applied to the badges at once, saved in the session on demand."""

from __future__ import annotations

from PySide6.QtCore import Signal
from PySide6.QtWidgets import QDoubleSpinBox, QGridLayout, QGroupBox, QLabel, QPushButton

from studio.calibration.geometric.review import GEO_CHECKS, GeometryThresholds


class GeoThresholdsEditor(QGroupBox):
    """``changed(GeometryThresholds)`` on every edit; ``save_requested(GeometryThresholds)`` on Save."""

    changed = Signal(object)
    save_requested = Signal(object)

    def __init__(self, parent=None):
        super().__init__("Pass ≤ · warn ≤ · else fail (badges follow every edit)", parent)
        grid = QGridLayout(self)
        for col, text in enumerate(("check", "judges", "pass ≤", "warn ≤")):
            grid.addWidget(QLabel(f"<b>{text}</b>"), 0, col)
        self.spins: dict[str, tuple[QDoubleSpinBox, QDoubleSpinBox]] = {}
        for row, (key, (title, unit, _scale, subject)) in enumerate(GEO_CHECKS.items(), start=1):
            grid.addWidget(QLabel(f"{title} ({unit.strip()})"), row, 0)
            grid.addWidget(QLabel(subject), row, 1)
            pair = (self._spin(), self._spin())
            grid.addWidget(pair[0], row, 2)
            grid.addWidget(pair[1], row, 3)
            self.spins[key] = pair
        self.save_button = QPushButton("Save thresholds")
        self.save_button.setToolTip("Store these thresholds in the session (every reviewer sees them)")
        self.save_button.clicked.connect(lambda: self.save_requested.emit(self.thresholds()))
        grid.addWidget(self.save_button, len(GEO_CHECKS) + 1, 3)
        grid.setRowStretch(len(GEO_CHECKS) + 2, 1)
        self._updating = False
        self.set_thresholds(GeometryThresholds())

    def _spin(self) -> QDoubleSpinBox:
        spin = QDoubleSpinBox()
        spin.setDecimals(3)
        spin.setRange(0.0, 100000.0)
        spin.setSingleStep(0.05)
        spin.valueChanged.connect(self._edited)
        return spin

    def set_thresholds(self, t: GeometryThresholds) -> None:
        self._updating = True
        for key, (lo, hi) in self.spins.items():
            scale = GEO_CHECKS[key][2]
            lo.setValue(getattr(t, key)[0] * scale)
            hi.setValue(getattr(t, key)[1] * scale)
        self._updating = False

    def thresholds(self) -> GeometryThresholds:
        return GeometryThresholds(**{k: (lo.value() / GEO_CHECKS[k][2], hi.value() / GEO_CHECKS[k][2])
                                     for k, (lo, hi) in self.spins.items()})

    def set_value(self, key: str, pass_max: float, warn_max: float) -> None:
        """One pair in display units, as a supervisor types it."""
        lo, hi = self.spins[key]
        self._updating = True
        lo.setValue(pass_max)
        self._updating = False
        hi.setValue(warn_max)

    def _edited(self) -> None:
        if not self._updating:
            self.changed.emit(self.thresholds())
