"""Small pieces of the rig panel: status lamps, the rig-kind badge, camera tiles."""

from __future__ import annotations

from PySide6.QtWidgets import QFrame, QHBoxLayout, QLabel, QPushButton, QVBoxLayout

GREY = "#8b949e"
STATE_COLOURS = {"ready": "#2ea043", "busy": "#d29922", "connecting": "#388bfd",
                 "fault": "#f85149", "absent": GREY, "closed": GREY, "disconnected": GREY}
#: what the operator is driving, unmistakably: a real board, the real firmware in simavr, or the
#: Python model (nothing is filmed on the last two)
KINDS = {"live": ("LIVE", "#f85149", "a real rig controller: takes trigger the cameras"),
         "emulator": ("EMULATOR", "#a371f7", "the real firmware in simavr: nothing is filmed"),
         "simulator": ("SIMULATOR", "#d29922", "sim:// — a Python model of the firmware: nothing is filmed"),
         "none": ("NOT CONNECTED", "#6e7681", "choose a port and connect")}


def rig_kind(url: str | None, emulated: bool = False) -> str:
    """``live``, ``emulator``, ``simulator`` or ``none`` for a port URL."""
    if not url:
        return "none"
    if url.startswith("sim://"):
        return "simulator"
    if emulated or "simavr" in url or url.startswith("loop://"):
        return "emulator"
    return "live"


def _dot(colour: str, size: int = 14) -> str:
    return (f"background:{colour}; border-radius:{size // 2}px; min-width:{size}px; "
            f"max-width:{size}px; min-height:{size}px; max-height:{size}px;")


class Lamp(QLabel):
    def __init__(self, colour: str = GREY, size: int = 14):
        super().__init__()
        self._size = size
        self.colour = colour
        self.set(colour)

    def set(self, colour: str) -> None:
        self.colour = colour
        self.setStyleSheet(_dot(colour, self._size))


class KindBadge(QLabel):
    """LIVE / EMULATOR / SIMULATOR / NOT CONNECTED, white on its colour."""

    def __init__(self):
        super().__init__()
        self.kind = "none"
        self.show_kind("none")

    def show_kind(self, kind: str) -> None:
        self.kind = kind
        text, colour, tip = KINDS[kind]
        self.setText(text)
        self.setToolTip(tip)
        self.setStyleSheet(f"QLabel {{ background:{colour}; color:white; font-weight:bold; "
                           "border-radius:3px; padding:2px 8px; }")


class CameraTile(QFrame):
    """One camcorder: name, filter tag, record state lamp, per-camera record toggle."""

    def __init__(self, number: int, name: str, filtered: bool, pin: str):
        super().__init__()
        self.number = number
        self.filtered = filtered
        self.setFrameShape(QFrame.Shape.StyledPanel)
        self.setObjectName(f"camera-{number}")
        lay = QVBoxLayout(self)
        lay.setContentsMargins(4, 3, 4, 3)
        lay.setSpacing(2)
        top = QHBoxLayout()
        self.lamp = Lamp("#30363d", 12)
        title = QLabel(f"<b>C{number}</b> {name}")
        title.setToolTip(f"camera {number}, trigger on {pin}")
        top.addWidget(self.lamp)
        top.addWidget(title, 1)
        lay.addLayout(top)
        self.state_label = QLabel("")
        lay.addWidget(self.state_label)
        self.button = QPushButton("Record")
        self.button.setCheckable(True)
        self.button.setToolTip(f"start/stop recording on camera {number} only")
        lay.addWidget(self.button)
        self.show_unknown()

    def show_unknown(self) -> None:
        self.lamp.set("#30363d")
        self.state_label.setText("? unknown" + ("  · filter" if self.filtered else ""))
        self.state_label.setStyleSheet(f"color:{GREY};")
        self.button.blockSignals(True)
        self.button.setChecked(False)
        self.button.setText("Record")
        self.button.blockSignals(False)

    def show_state(self, recording: bool, triggering: bool) -> None:
        self.lamp.set("#f85149" if recording else "#30363d")
        extra = "  · filter" if self.filtered else ""
        self.state_label.setText(("● REC" if recording else "idle") + ("  · pulse" if triggering else "") + extra)
        self.state_label.setStyleSheet("color:#f85149; font-weight:bold;" if recording else f"color:{GREY};")
        self.button.blockSignals(True)
        self.button.setChecked(recording)
        self.button.setText("Stop" if recording else "Record")
        self.button.blockSignals(False)
