"""A take's timeline: a slider over its reconstructed flashes, play/pause, the flash shown.

Playback asks for the next flash only once the one asked before is on screen (``ready()``), so a
slow load lowers the frame rate instead of queuing work; the rate is at most ``fps``.
"""

from __future__ import annotations

from PySide6.QtCore import Qt, QTimer, Signal
from PySide6.QtWidgets import QHBoxLayout, QLabel, QPushButton, QSlider, QSpinBox, QWidget


class Timeline(QWidget):
    """``flash_requested(flash)`` when the user (or playback) moves to a flash."""

    flash_requested = Signal(int)

    def __init__(self, parent=None, fps: float = 8.0):
        super().__init__(parent)
        self.flashes: list[int] = []
        self._waiting = False
        self.play_button = QPushButton("▶ Play")
        self.play_button.setCheckable(True)
        self.play_button.setToolTip("Play the take's flashes (Space)")
        self.play_button.toggled.connect(self._toggled)
        self.slider = QSlider(Qt.Orientation.Horizontal)
        self.slider.setEnabled(False)
        self.slider.valueChanged.connect(self._moved)
        self.label = QLabel("no flashes")
        self.label.setMinimumWidth(110)
        self.fps = QSpinBox()
        self.fps.setRange(1, 30)
        self.fps.setValue(int(fps))
        self.fps.setSuffix(" fps")
        self.fps.setToolTip("Playback rate at most (a flash still loading holds the next one)")
        self.fps.valueChanged.connect(lambda v: self.timer.setInterval(int(1000 / v)))
        self.timer = QTimer(self)
        self.timer.setInterval(int(1000 / fps))
        self.timer.timeout.connect(self._tick)
        row = QHBoxLayout(self)
        row.setContentsMargins(0, 0, 0, 0)
        for w in (self.play_button, self.slider, self.label, self.fps):
            row.addWidget(w)
        row.setStretch(1, 1)

    def set_flashes(self, flashes: list[int], current: int | None = None) -> None:
        self.stop()
        self.flashes = list(flashes)
        self.slider.blockSignals(True)
        self.slider.setRange(0, max(len(flashes) - 1, 0))
        self.slider.setValue(self.flashes.index(current) if current in self.flashes else 0)
        self.slider.blockSignals(False)
        self.slider.setEnabled(len(flashes) > 1)
        self.play_button.setEnabled(len(flashes) > 1)
        self._show_label()

    def set_current(self, flash: int) -> None:
        """Show ``flash`` as current without asking for it."""
        if flash in self.flashes:
            self.slider.blockSignals(True)
            self.slider.setValue(self.flashes.index(flash))
            self.slider.blockSignals(False)
            self._show_label()

    def current(self) -> int | None:
        return self.flashes[self.slider.value()] if self.flashes else None

    def ready(self) -> None:
        """The flash asked for is shown: playback may move on."""
        self._waiting = False

    def playing(self) -> bool:
        return self.timer.isActive()

    def play(self) -> None:
        self.play_button.setChecked(True)

    def stop(self) -> None:
        self.play_button.setChecked(False)

    def _toggled(self, on: bool) -> None:
        self.play_button.setText("⏸ Pause" if on else "▶ Play")
        if on:
            self._waiting = False
            self.timer.start()
        else:
            self.timer.stop()

    def _tick(self) -> None:
        if self._waiting or len(self.flashes) < 2:
            return
        self.slider.setValue((self.slider.value() + 1) % len(self.flashes))

    def _moved(self, _index: int) -> None:
        self._show_label()
        self._waiting = True
        self.flash_requested.emit(self.current())

    def _show_label(self) -> None:
        if not self.flashes:
            self.label.setText("no flashes")
            return
        i = self.slider.value()
        self.label.setText(f"flash {self.flashes[i]}  ({i + 1}/{len(self.flashes)})")
