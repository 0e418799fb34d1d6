"""The real rig firmware, compiled with arduino-mk and run in simavr behind a pty.

- :func:`build` compiles ``resources/firmware/rigctl`` (avr-gcc via Debian's arduino-mk) and the
  libsimavr harness ``resources/firmware/simavr-harness`` into a cache folder keyed by a hash
  of their sources, so a second call costs nothing. Nothing is built inside the checkout.
- :class:`FirmwareEmulator` runs the ELF in the harness: ``.port`` is the pty to open like a real
  ``/dev/ttyACM0``; ``.pinlog`` records every GPIO edge with its simulated CPU cycle.
- :func:`read_pinlog`, :func:`edges` and :func:`pulse_train` turn the pin log into times (s),
  periods and widths, so tests measure the strobe and the triggers as an oscilloscope would.

Needs (Debian 12): gcc-avr avr-libc arduino-core-avr arduino-mk make, and for the harness a C
compiler with simavr libsimavr-dev libsimavrparts1 libelf-dev. :func:`missing_tools` says what is
absent. ``STUDIO_CACHE_DIR`` moves the cache (default ``~/.cache/six-primary-studio``).
"""

from __future__ import annotations

import fcntl
import hashlib
import os
import shutil
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path

from studio.resources import resource_path

F_CPU = 16_000_000  # Hz, the Uno's crystal; one pin-log cycle = 62.5 ns
ARDUINO_MK = Path("/usr/share/arduino/Arduino.mk")
SIMAVR_HEADER = Path("/usr/include/simavr/sim_avr.h")
#: Pin-log port bits → Arduino Uno pin names.
PORT_PINS = {**{f"D{i}": f"D{i}" for i in range(8)},
             **{f"B{i}": f"D{8 + i}" for i in range(6)},
             **{f"C{i}": f"A{i}" for i in range(6)}}


class EmulatorError(RuntimeError):
    """The firmware or harness could not be built or started (message says why)."""


def missing_tools() -> list[str]:
    """What the emulator needs and this machine lacks (empty = ready), as Debian package hints."""
    out = []
    if not shutil.which("make"):
        out.append("make (apt-get install make)")
    if not shutil.which("avr-gcc"):
        out.append("avr-gcc (apt-get install gcc-avr avr-libc)")
    if not ARDUINO_MK.exists():
        out.append("arduino-mk (apt-get install arduino-mk arduino-core-avr)")
    if not shutil.which(os.environ.get("CC", "cc")):
        out.append("a C compiler (apt-get install gcc)")
    if not SIMAVR_HEADER.exists():
        out.append("libsimavr headers (apt-get install simavr libsimavr-dev libsimavrparts1 libelf-dev)")
    return out


def cache_dir() -> Path:
    base = os.environ.get("STUDIO_CACHE_DIR") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"), "six-primary-studio")
    return Path(base)


def _sources_hash(folder: Path) -> str:
    h = hashlib.sha256()
    for path in sorted(folder.iterdir()):
        if path.is_file() and path.suffix in (".ino", ".c", ".h", ".cpp", "") and \
                path.name not in ("rig_sim",):
            h.update(path.name.encode())
            h.update(path.read_bytes())
    return h.hexdigest()[:16]


@dataclass(frozen=True)
class Build:
    elf: Path  # the firmware, as flashed on a board (plus .hex beside it)
    harness: Path  # the simavr harness executable


def build(into: str | Path | None = None, quiet: bool = True) -> Build:
    """Compile firmware and harness (cached by source hash); returns their paths.

    Raises :class:`EmulatorError` naming the missing tools or quoting the compiler's errors.
    """
    missing = missing_tools()
    if missing:
        raise EmulatorError("cannot build the rig firmware emulator; missing: " + ", ".join(missing))
    fw_src = resource_path("firmware", "rigctl")
    h_src = resource_path("firmware", "simavr-harness")
    root = Path(into) if into is not None else cache_dir() / "firmware"
    fw_dir = root / f"rigctl-{_sources_hash(fw_src)}"
    h_dir = root / f"harness-{_sources_hash(h_src)}"
    root.mkdir(parents=True, exist_ok=True)
    with open(root / ".build.lock", "w") as lock:  # tests and `studio rig emulate` may race
        fcntl.flock(lock, fcntl.LOCK_EX)
        elf = fw_dir / "rigctl.elf"
        if not elf.exists():
            _make(["make", "-C", str(fw_src), f"OBJDIR={fw_dir}"], "firmware", quiet)
        harness = h_dir / "rig_sim"
        if not harness.exists():
            _make(["make", "-C", str(h_src), f"OUT={h_dir}"], "simavr harness", quiet)
    if not elf.exists() or not harness.exists():
        raise EmulatorError(f"build finished but {elf} or {harness} is missing")
    return Build(elf, harness)


def _make(cmd: list[str], what: str, quiet: bool) -> None:
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        tail = "\n".join((proc.stdout + proc.stderr).strip().splitlines()[-25:])
        raise EmulatorError(f"building the {what} failed ({' '.join(cmd)}):\n{tail}")
    if not quiet:
        print(proc.stdout[-2000:])


class FirmwareEmulator:
    """The firmware running in simavr. Use as a context manager, or :meth:`start`/:meth:`stop`.

    ``speed``: simulated seconds per wall-clock second (1 = real time, what a host talking to it
    expects; 0 = as fast as possible, for tests that need many simulated seconds).
    ``pinlog``: file for the pin log (``None``: none). ``link``: a stable symlink to the pty.
    """

    def __init__(self, speed: float = 1.0, pinlog: str | Path | None = None,
                 link: str | Path | None = None, build_into: str | Path | None = None,
                 stop_after_s: float = 0.0):
        self.speed = speed
        self.pinlog = Path(pinlog) if pinlog else None
        self.link = Path(link) if link else None
        self.build_into = build_into
        self.stop_after_s = stop_after_s
        self.port: str | None = None
        self.proc: subprocess.Popen | None = None
        self.build: Build | None = None

    def start(self, timeout: float = 10.0) -> "FirmwareEmulator":
        self.build = build(self.build_into)
        cmd = [str(self.build.harness), "-s", str(self.speed)]
        if self.pinlog:
            cmd += ["-l", str(self.pinlog)]
        if self.link:
            cmd += ["-L", str(self.link)]
        if self.stop_after_s:
            cmd += ["-t", str(self.stop_after_s)]
        cmd.append(str(self.build.elf))
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                     text=True, bufsize=1)
        deadline = time.monotonic() + timeout
        assert self.proc.stdout is not None
        while time.monotonic() < deadline:
            line = self.proc.stdout.readline()
            if not line:
                err = self.proc.stderr.read() if self.proc.stderr else ""
                raise EmulatorError(f"the simavr harness exited before opening its pty: {err.strip()}")
            if line.startswith("PTY "):
                self.port = line.split(" ", 1)[1].strip()
                return self
        self.stop()
        raise EmulatorError("the simavr harness did not report its pty in time")

    @property
    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def stop(self, timeout: float = 5.0) -> int | None:
        """Stop the simulation (SIGTERM; the pin log is flushed); returns the exit code."""
        if self.proc is None:
            return None
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        for stream in (self.proc.stdout, self.proc.stderr):
            if stream:
                stream.close()
        return self.proc.returncode

    def __enter__(self) -> "FirmwareEmulator":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()


# -- the pin log --------------------------------------------------------------------------------
@dataclass(frozen=True)
class Edge:
    cycle: int  # simulated CPU cycle
    pin: str  # Arduino name, e.g. "D9", "A0"
    level: int  # 0 or 1

    @property
    def t(self) -> float:
        """Simulated time, seconds."""
        return self.cycle / F_CPU


def read_pinlog(path: str | Path) -> list[Edge]:
    """Every logged level change, in order (``#`` lines are comments). The harness is still
    writing while we read: a last line without its newline is not complete yet and is left for
    the next read (found by a CI run under load that split a line)."""
    out = []
    with open(path) as fh:
        for line in fh:
            if not line.endswith("\n"):
                break
            if not line.strip() or line.startswith("#"):
                continue
            cycle, port_bit, level = line.split()
            out.append(Edge(int(cycle), PORT_PINS.get(port_bit, port_bit), int(level)))
    return out


def edges(log: list[Edge], pin: str, since_cycle: int = 0) -> list[Edge]:
    return [e for e in log if e.pin == pin and e.cycle >= since_cycle]


@dataclass(frozen=True)
class PulseTrain:
    """High pulses of one pin: rising-edge times and widths (s)."""

    rises: list[float]
    widths: list[float]

    @property
    def periods(self) -> list[float]:
        return [b - a for a, b in zip(self.rises, self.rises[1:])]


def pulse_train(log: list[Edge], pin: str, since_cycle: int = 0, until_cycle: int | None = None,
                max_width_s: float | None = None) -> PulseTrain:
    """Complete high pulses of ``pin`` (rise then fall) between the given cycles.

    ``max_width_s`` drops "pulses" longer than that (e.g. the strobe gate's steady-high level
    between strobe runs).
    """
    rises, widths = [], []
    rise: Edge | None = None
    for e in edges(log, pin, since_cycle):
        if until_cycle is not None and e.cycle > until_cycle:
            break
        if e.level == 1:
            rise = e
        elif rise is not None:
            w = e.t - rise.t
            if max_width_s is None or w <= max_width_s:
                rises.append(rise.t)
                widths.append(w)
            rise = None
    return PulseTrain(rises, widths)
