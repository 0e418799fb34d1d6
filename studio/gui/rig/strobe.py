"""The strobe: preset, frequency, pulse width, phase, pulse count, start/stop, live indicator."""

from __future__ import annotations

from PySide6.QtCore import Signal
from PySide6.QtGui import QFont
from PySide6.QtWidgets import QComboBox, QDoubleSpinBox, QGridLayout, QGroupBox, QHBoxLayout, QLabel, QPushButton, QSpinBox

from studio.gui.rig.widgets import GREY, Lamp
from studio.rig import protocol as P


class StrobeBox(QGroupBox):
    """``start_requested`` / ``stop_requested``; :meth:`command` is the ``STROBE CFG`` of the form."""

    start_requested = Signal()
    stop_requested = Signal()

    def __init__(self, config):
        super().__init__("Strobe — camera sync")
        self.config = config
        form = QGridLayout(self)
        self.preset_combo = QComboBox()
        self.preset_combo.addItems(list(config.presets))
        self.preset_combo.currentTextChanged.connect(self.apply_preset)
        self.freq_spin = QDoubleSpinBox()
        self.freq_spin.setRange(1.0, 200.0)
        self.freq_spin.setDecimals(3)
        self.freq_spin.setSuffix(" Hz")
        self.width_spin = QSpinBox()
        self.width_spin.setRange(P.WIDTH_US_MIN, 500_000)
        self.width_spin.setSuffix(" µs")
        self.phase_spin = QSpinBox()
        self.phase_spin.setRange(0, 999_999)
        self.phase_spin.setSuffix(" µs")
        self.count_spin = QSpinBox()
        self.count_spin.setRange(0, P.COUNT_MAX)
        self.count_spin.setSpecialValueText("until stopped")
        for row, (label, w) in enumerate([("Preset", self.preset_combo), ("Frequency", self.freq_spin),
                                          ("Pulse width", self.width_spin), ("Phase", self.phase_spin),
                                          ("Pulses", self.count_spin)]):
            form.addWidget(QLabel(label), row, 0)
            form.addWidget(w, row, 1, 1, 2)
        self.start_button = QPushButton("Start strobe")
        self.stop_button = QPushButton("Stop strobe")
        self.start_button.clicked.connect(self.start_requested.emit)
        self.stop_button.clicked.connect(self.stop_requested.emit)
        form.addWidget(self.start_button, 5, 1)
        form.addWidget(self.stop_button, 5, 2)
        ind = QHBoxLayout()
        self.lamp = Lamp("#30363d", 16)
        self.label = QLabel("strobe state unknown — rig not connected")
        f = QFont()
        f.setBold(True)
        self.label.setFont(f)
        ind.addWidget(self.lamp)
        ind.addWidget(self.label, 1)
        form.addLayout(ind, 6, 0, 1, 3)
        self.controls = [self.start_button, self.stop_button]
        self.preset_combo.setCurrentText(config.default_preset)
        self.apply_preset(config.default_preset)

    def apply_preset(self, name: str) -> None:
        preset = self.config.presets.get(name)
        if preset is None:
            return
        self.freq_spin.setValue(preset.freq_hz)
        self.width_spin.setValue(preset.width_us)
        self.phase_spin.setValue(preset.phase_us)
        self.count_spin.setValue(preset.count)

    def command(self) -> P.Command:
        """The form's ``STROBE CFG`` (``ValueError`` naming an out-of-range value)."""
        return P.strobe_cfg(self.freq_spin.value(), self.width_spin.value(), self.phase_spin.value(),
                            self.count_spin.value())

    def settings(self):
        """The form's strobe for a take (runs until the take stops; ``ValueError`` if out of range)."""
        from studio.rig.takes import StrobeSettings

        s = StrobeSettings(self.freq_spin.value(), self.width_spin.value(), self.phase_spin.value())
        s.command()   # validated as the firmware will
        return s

    def show_status(self, status, blink: bool) -> None:
        if status is None:
            self.lamp.set("#30363d")
            self.label.setText("strobe state unknown — rig not connected")
            self.label.setStyleSheet(f"color:{GREY};")
        elif not status.strobe_running:
            self.lamp.set("#30363d")
            self.label.setText("strobe off" + (f" · {status.pulses} flashes last run" if status.pulses else ""))
            self.label.setStyleSheet("")
        else:
            self.lamp.set("#f2cc60" if blink else "#9e6a03")
            self.label.setText(f"STROBING {status.freq_hz:.3f} Hz · {status.width_us / 1000:.1f} ms · "
                               f"{status.pulses} flashes")
            self.label.setStyleSheet("color:#d29922;")
