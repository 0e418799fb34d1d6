"""The eight camcorders by stereo pair, with record-all / stop-all."""

from __future__ import annotations

from PySide6.QtCore import Signal
from PySide6.QtWidgets import QGroupBox, QHBoxLayout, QPushButton, QVBoxLayout

from studio.gui.rig.widgets import CameraTile


class CamerasBox(QGroupBox):
    """``record_requested(selection, start)``: a camera number or ``"all"``."""

    record_requested = Signal(object, bool)

    def __init__(self, config):
        super().__init__("Cameras — 4 stereo pairs")
        lay = QVBoxLayout(self)
        row = QHBoxLayout()
        self.tiles: dict[int, CameraTile] = {}
        for pair, members in config.pairs().items():
            box = QGroupBox(f"Pair {pair}")
            bl = QHBoxLayout(box)
            bl.setContentsMargins(3, 3, 3, 3)
            for cam in members:
                short = cam.name.replace(f"pair {pair} ", "").replace(" (filter)", "")
                tile = CameraTile(cam.number, short, cam.filtered, cam.pin)
                tile.button.clicked.connect(lambda checked, n=cam.number: self.record_requested.emit(n, checked))
                bl.addWidget(tile)
                self.tiles[cam.number] = tile
            row.addWidget(box)
        lay.addLayout(row)
        buttons = QHBoxLayout()
        self.record_all = QPushButton("● Record all")
        self.stop_all = QPushButton("■ Stop all")
        self.record_all.clicked.connect(lambda: self.record_requested.emit("all", True))
        self.stop_all.clicked.connect(lambda: self.record_requested.emit("all", False))
        buttons.addStretch(1)
        buttons.addWidget(self.record_all)
        buttons.addWidget(self.stop_all)
        lay.addLayout(buttons)
        self.controls = [self.record_all, self.stop_all, *(t.button for t in self.tiles.values())]

    def show_status(self, status) -> None:
        for n, tile in self.tiles.items():
            if status is None:
                tile.show_unknown()
            else:
                tile.show_state(status.camera_recording(n), bool(status.triggering >> (n - 1) & 1))
