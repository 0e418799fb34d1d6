"""Finding the rig: serial ports that look like an Arduino, plus the emulators.

:func:`discover` lists :class:`PortCandidate` s, the likely boards first: USB ports whose vendor
id is Arduino's (or a common Uno clone's USB-serial chip), then other serial ports, then a
running ``studio rig emulate`` (found through the link file it writes, see
:func:`emulator_link_path`), then the in-process ``sim://`` emulator.
"""

from __future__ import annotations

import os
import stat
import tempfile
from dataclasses import dataclass
from pathlib import Path

from serial.tools import list_ports

#: USB vendor ids → maker. Arduino's own first; then the USB-serial chips on Uno clones.
ARDUINO_VIDS = {0x2341: "Arduino", 0x2A03: "Arduino (arduino.org)", 0x1B4F: "SparkFun"}
CLONE_VIDS = {0x1A86: "WCH CH340 (Uno clone)", 0x0403: "FTDI (older Arduino)",
              0x10C4: "Silicon Labs CP210x"}
SIM_URL = "sim://demo"
#: the emulator's pty link's name in :func:`runtime_dir`
LINK_NAME = "studio-rig-emulator-pty"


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


class RuntimeDirError(RuntimeError):
    """The per-user runtime folder exists but is not private to this user (see :func:`runtime_dir`)."""


def _private(path: Path) -> bool:
    """A real folder (not a symlink) owned by this user that nobody else may enter or list."""
    try:
        st = os.lstat(path)
    except OSError:
        return False
    return stat.S_ISDIR(st.st_mode) and st.st_uid == os.getuid() and not st.st_mode & 0o077


def runtime_dir(create: bool = True) -> Path:
    """This user's private folder for runtime files (the emulator's pty link).

    ``$XDG_RUNTIME_DIR`` when it is private (systemd makes it ``/run/user/UID``, mode 0700);
    otherwise ``<tmp>/six-primary-studio-UID``, made with mode 0700 and checked to be a real folder
    owned by this user with no group/other access — a predictable name in a shared /tmp is safe
    only so (another user could otherwise plant the link and receive the rig's commands; the
    same rule as tmux's ``/tmp/tmux-UID``). Raises :class:`RuntimeDirError` naming the folder when
    it is not private. ``create=False`` only computes the path (nothing made or checked).
    """
    xdg = os.environ.get("XDG_RUNTIME_DIR")
    if xdg and _private(Path(xdg)):
        return Path(xdg)
    path = Path(tempfile.gettempdir()) / f"six-primary-studio-{os.getuid()}"
    if not create:
        return path
    try:
        os.mkdir(path, 0o700)
    except FileExistsError:
        pass
    if not _private(path):
        raise RuntimeDirError(
            f"{path} is not a private folder of this user (it must be a folder owned by uid "
            f"{os.getuid()} with mode 0700): remove it, or set XDG_RUNTIME_DIR to a private folder")
    return path


def emulator_link_path() -> Path:
    """Where ``studio rig emulate`` puts a symlink to its pty: in :func:`runtime_dir` (one per user)."""
    return runtime_dir() / LINK_NAME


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
        # a link in a folder that is not private may be someone else's: never offer it
        link = runtime_dir(create=False) / LINK_NAME
        if _private(link.parent) and link.is_symlink() and link.exists():
            found.append(PortCandidate(str(link), f"studio rig emulate (real firmware in simavr, "
                                       f"{os.readlink(link)})", "emulator"))
        found.append(PortCandidate(SIM_URL, "in-process emulator (sim://, no hardware)", "sim"))
    return found
