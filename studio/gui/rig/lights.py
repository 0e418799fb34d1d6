"""The nine LED panels: one toggle each, all on, all off."""

from __future__ import annotations

from PySide6.QtCore import Signal
from PySide6.QtWidgets import QGridLayout, QGroupBox, QPushButton


class LightsBox(QGroupBox):
    """``light_requested(selection, on)``: a panel number or ``"all"``."""

    light_requested = Signal(object, bool)

    def __init__(self, config):
        super().__init__("Lights — 9 LED panels")
        grid = QGridLayout(self)
        self.buttons: dict[int, QPushButton] = {}
        for panel in config.panels:
            b = QPushButton(f"{panel.number} {panel.name}")
            b.setCheckable(True)
            b.setMinimumHeight(30)
            b.setToolTip(f"panel {panel.number} ({panel.name}), enable on {panel.pin}")
            b.setObjectName(f"light-{panel.number}")
            b.setStyleSheet("QPushButton:checked { background:#f2cc60; color:#1f2328; font-weight:bold; }")
            b.clicked.connect(lambda checked, n=panel.number: self.light_requested.emit(n, checked))
            grid.addWidget(b, (panel.number - 1) // 3, (panel.number - 1) % 3)
            self.buttons[panel.number] = b
        self.all_on = QPushButton("All on")
        self.all_off = QPushButton("All off")
        self.all_on.clicked.connect(lambda: self.light_requested.emit("all", True))
        self.all_off.clicked.connect(lambda: self.light_requested.emit("all", False))
        grid.addWidget(self.all_on, 3, 0)
        grid.addWidget(self.all_off, 3, 1)
        self.controls = [*self.buttons.values(), self.all_on, self.all_off]

    def show_lights(self, on) -> None:
        """``on(n) -> bool`` per panel, or None for unknown (all shown off)."""
        for n, b in self.buttons.items():
            b.blockSignals(True)
            b.setChecked(bool(on(n)) if on is not None else False)
            b.blockSignals(False)
