"""The supervisor's pass/warn thresholds: edited here, applied to the badges at once, saved on demand."""

from __future__ import annotations

from PySide6.QtCore import Signal
from PySide6.QtWidgets import QDoubleSpinBox, QGridLayout, QGroupBox, QLabel, QPushButton

from studio.calibration.result import Thresholds
from studio.calibration.review import CHECKS

#: editable pass/warn pairs (key of Thresholds) with their step in display units
PAIRS = ("heldout_median_de", "heldout_p95_de", "heldout_rel_median", "heldout_rel_p95", "tone_rms",
         "response_uncertainty")


class ThresholdsEditor(QGroupBox):
    """``changed(Thresholds)`` on every edit; ``save_requested(Thresholds)`` on Save."""

    changed = Signal(object)
    save_requested = Signal(object)

    def __init__(self, parent=None):
        super().__init__("Pass ≤ · warn ≤ · else fail (badges follow every edit)", parent)
        grid = QGridLayout(self)
        grid.addWidget(QLabel("check"), 0, 0)
        grid.addWidget(QLabel("pass ≤"), 0, 1)
        grid.addWidget(QLabel("warn ≤"), 0, 2)
        self.spins: dict[str, tuple[QDoubleSpinBox, QDoubleSpinBox]] = {}
        for row, key in enumerate(PAIRS, start=1):
            title, unit = CHECKS[key][:2]
            grid.addWidget(QLabel(f"{title}{' (' + unit + ')' if unit else ''}"), row, 0)
            pair = (self._spin(), self._spin())
            for col, spin in enumerate(pair, start=1):
                grid.addWidget(spin, row, col)
            self.spins[key] = pair
        row = len(PAIRS) + 1
        grid.addWidget(QLabel("Outlier: held-out ΔE₀₀ > · or relative error > (%)"), row, 0)
        self.outlier = self._spin()
        self.outlier_rel = self._spin()
        grid.addWidget(self.outlier, row, 1)
        grid.addWidget(self.outlier_rel, row, 2)
        row += 1
        self.save_button = QPushButton("Save thresholds")
        self.save_button.setToolTip("Store these thresholds in the session (every reviewer sees them)")
        self.save_button.clicked.connect(lambda: self.save_requested.emit(self.thresholds()))
        grid.addWidget(self.save_button, row, 2)
        grid.setRowStretch(row + 1, 1)
        self._updating = False
        self.set_thresholds(Thresholds())

    def _spin(self) -> QDoubleSpinBox:
        spin = QDoubleSpinBox()
        spin.setDecimals(2)
        spin.setRange(0.0, 1000.0)
        spin.setSingleStep(0.1)
        spin.valueChanged.connect(self._edited)
        return spin

    def set_thresholds(self, t: Thresholds) -> None:
        self._updating = True
        for key, (lo, hi) in self.spins.items():
            scale = CHECKS[key][2]
            lo.setValue(getattr(t, key)[0] * scale)
            hi.setValue(getattr(t, key)[1] * scale)
        self.outlier.setValue(t.outlier_de)
        self.outlier_rel.setValue(100.0 * t.outlier_rel)
        self._updating = False

    def thresholds(self) -> Thresholds:
        """The thresholds as edited (stored units)."""
        pairs = {key: (lo.value() / CHECKS[key][2], hi.value() / CHECKS[key][2])
                 for key, (lo, hi) in self.spins.items()}
        return Thresholds(**pairs, outlier_de=self.outlier.value(), outlier_rel=self.outlier_rel.value() / 100.0)

    def set_value(self, key: str, pass_max: float, warn_max: float) -> None:
        """Set one pair in display units (as typed), e.g. ``("tone_rms", 1.0, 2.0)`` for %."""
        lo, hi = self.spins[key]
        lo.setValue(pass_max)
        hi.setValue(warn_max)

    def _edited(self) -> None:
        if not self._updating:
            self.changed.emit(self.thresholds())
