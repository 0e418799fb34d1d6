"""Finding the rig: serial ports that look like an Arduino, plus the emulators.

:func:`discover` lists :class:`PortCandidate` s, the likely boards first: USB ports whose vendor
id is Arduino's (or a common Uno clone's USB-serial chip), then other serial ports, then a
running ``studio rig emulate`` (found through the link file it writes, see
:func:`emulator_link_path`), then the in-process ``sim://`` emulator.
"""

from __future__ import annotations

import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

from serial.tools import list_ports

#: USB vendor ids → maker. Arduino's own first; then the USB-serial chips on Uno clones.
ARDUINO_VIDS = {0x2341: "Arduino", 0x2A03: "Arduino (arduino.org)", 0x1B4F: "SparkFun"}
CLONE_VIDS = {0x1A86: "WCH CH340 (Uno clone)", 0x0403: "FTDI (older Arduino)",
              0x10C4: "Silicon Labs CP210x"}
SIM_URL = "sim://demo"


@dataclass(frozen=True)
class PortCandidate:
    url: str
    description: str
    kind: str  # "arduino", "usb-serial", "serial", "emulator", "sim"
    vid: int | None = None
    pid: int | None = None
    serial_number: str | None = None

    @property
    def label(self) -> str:
        return f"{self.url} — {self.description}"


def emulator_link_path() -> Path:
    """Where ``studio rig emulate`` puts a symlink to its pty (one per user)."""
    base = os.environ.get("XDG_RUNTIME_DIR") or tempfile.gettempdir()
    return Path(base) / f"studio-rig-emulator-{os.getuid()}"


def classify(vid: int | None) -> str:
    if vid in ARDUINO_VIDS:
        return "arduino"
    if vid in CLONE_VIDS:
        return "usb-serial"
    return "serial"


def discover(include_emulators: bool = True) -> list[PortCandidate]:
    """Ports to offer, most likely rig first (see the module docstring)."""
    found = []
    for info in list_ports.comports():
        kind = classify(info.vid)
        maker = ARDUINO_VIDS.get(info.vid) or CLONE_VIDS.get(info.vid)
        desc = info.description or info.device
        if maker and maker not in desc:
            desc = f"{desc} ({maker})"
        found.append(PortCandidate(info.device, desc, kind, info.vid, info.pid, info.serial_number))
    order = {"arduino": 0, "usb-serial": 1, "serial": 2}
    found.sort(key=lambda c: (order[c.kind], c.url))
    if include_emulators:
        link = emulator_link_path()
        if link.is_symlink() and link.exists():
            found.append(PortCandidate(str(link), f"studio rig emulate (real firmware in simavr, "
                                       f"{os.readlink(link)})", "emulator"))
        found.append(PortCandidate(SIM_URL, "in-process emulator (sim://, no hardware)", "sim"))
    return found
