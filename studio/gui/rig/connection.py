"""The rig panel's connection bar: state lamp, LIVE/EMULATOR/SIMULATOR badge, port, connect."""

from __future__ import annotations

from PySide6.QtCore import Qt, Signal
from PySide6.QtWidgets import QComboBox, QHBoxLayout, QLabel, QPushButton, QSizePolicy, QVBoxLayout, QWidget

from studio.gui.rig.widgets import GREY, STATE_COLOURS, KindBadge, Lamp
from studio.rig.discovery import SIM_URL, discover

EMULATOR_CHOICE = "emulator: real firmware in simavr"


class ConnectionBar(QWidget):
    """``connect_requested(url)`` / ``disconnect_requested()``; the panel tells it the state."""

    connect_requested = Signal(str)
    disconnect_requested = Signal()

    def __init__(self, default_port: str | None = None):
        super().__init__()
        self.default_port = default_port
        self.emulator_links: set[str] = set()
        self.lamp = Lamp(STATE_COLOURS["disconnected"], 18)
        self.badge = KindBadge()
        self.state_label = QLabel("<b>Disconnected</b>")
        self.state_label.setMinimumWidth(100)
        self.detail_label = QLabel("choose a port and connect")
        self.detail_label.setStyleSheet(f"color:{GREY};")
        self.detail_label.setSizePolicy(QSizePolicy.Policy.Ignored, QSizePolicy.Policy.Preferred)
        self.port_combo = QComboBox()
        self.port_combo.setEditable(True)
        self.port_combo.setMinimumWidth(200)
        self.port_combo.setToolTip("serial port URL: /dev/ttyACM0, an emulator pty, socket://host:port or sim://NAME")
        self.refresh_button = QPushButton("↻")
        self.refresh_button.setToolTip("look for ports again")
        self.refresh_button.setFixedWidth(30)
        self.refresh_button.clicked.connect(self.refresh_ports)
        self.connect_button = QPushButton("Connect")
        self.connect_button.clicked.connect(self._clicked)
        self.connected = False
        row = QHBoxLayout()
        for w in (self.lamp, self.state_label, self.badge, self.port_combo, self.refresh_button, self.connect_button):
            row.addWidget(w)
        lay = QVBoxLayout(self)
        lay.setContentsMargins(0, 0, 0, 0)
        lay.addLayout(row)
        lay.addWidget(self.detail_label)
        self.refresh_ports()

    def _clicked(self) -> None:
        if self.connected:
            self.disconnect_requested.emit()
        else:
            self.connect_requested.emit(self.port_combo.currentText().strip())

    def refresh_ports(self) -> None:
        current = self.port_combo.currentText()
        self.port_combo.clear()
        cands = discover()   # cheap: reads sysfs
        for cand in cands:
            self.port_combo.addItem(cand.url, cand.description)
            self.port_combo.setItemData(self.port_combo.count() - 1, cand.description, Qt.ItemDataRole.ToolTipRole)
            if cand.kind == "emulator":
                self.emulator_links.add(cand.url)
        self.port_combo.addItem(EMULATOR_CHOICE, "build and run the real firmware in simavr")
        best = next((c.url for c in cands if c.kind in ("arduino", "usb-serial", "emulator")),
                    SIM_URL)  # a bare /dev/ttyS0 is never the rig: offer the emulator instead
        self.port_combo.setCurrentText(current or self.default_port or best)

    def set_connected(self, connected: bool, url: str = "") -> None:
        self.connected = connected
        self.connect_button.setText("Disconnect" if connected else "Connect")
        self.port_combo.setEnabled(not connected)
        if url and self.port_combo.currentText() != url:
            self.port_combo.setCurrentText(url)

    def show_state(self, state: str, detail: str, reconnecting: bool = False) -> None:
        if reconnecting:
            self.detail_label.setText(f"reconnecting to {detail}…")
            return
        self.lamp.set(STATE_COLOURS.get(state, GREY))
        self.state_label.setText(f"<b>{state.capitalize()}</b>")
        self.detail_label.setText(detail or ("choose a port and connect" if state == "disconnected" else ""))
        self.detail_label.setToolTip(detail)
        self.detail_label.setStyleSheet("color:#f85149; font-weight:bold;" if state == "fault" else f"color:{GREY};")
