"""The rig's wire protocol (version 1), pure functions: encode requests, parse replies and events.

Specification: ``docs/rig-protocol.md``; the firmware (``resources/firmware/rigctl``) and the
in-process emulator (:mod:`studio.rig.sim`) implement the same. Nothing here touches a port, so
every command/response pair is testable on its own.

A request is one ASCII line ``<id> <VERB> [ARGS...]*HH\\n`` (id 1..65535, ``*HH`` = CRC-8 of the
text before the ``*``, polynomial 0x07, init 0, upper-case hex). Replies are
``<id> OK [key=value...]*HH`` or ``<id> ERR <CODE> <message>*HH``; asynchronous events are
``! <NAME> t=<µs> [key=value...]*HH``. Device times ``t`` are the firmware's ``micros()``
(µs, wrapping at 2**32).

Host-side builders validate arguments with the firmware's own limits, so a bad value fails here
with a message naming the unit and the range, before anything is sent.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import Iterable, Union

PROTOCOL_VERSION = 1
LINE_MAX = 64  # request characters before the newline, checksum included
N_PANELS = 9
N_CAMERAS = 8
BAUDRATE = 115200

FREQ_MHZ_MIN, FREQ_MHZ_MAX = 1_000, 200_000  # strobe frequency, millihertz (1-200 Hz)
WIDTH_US_MIN = 10  # strobe pulse width, µs; at most half the period
COUNT_MAX = 1_000_000  # strobe pulses (0 = until STOP)
TRIG_WIDTH_MS_MIN, TRIG_WIDTH_MS_MAX = 1, 2000  # camera trigger pulse, ms
WDOG_MS_MIN, WDOG_MS_MAX = 100, 60_000  # host watchdog, ms (0 = off)
TIMER_TICKS_PER_S_X1000 = (2_000_000_000, 250_000_000, 62_500_000)  # Timer1 /8, /64, /256
TIMER_TICK_NS = (500, 4000, 16000)

#: Error codes the firmware sends, with what they mean.
ERROR_CODES = {
    "ID": "the line did not start with a request id 1..65535",
    "CRC": "the line's checksum did not match (corrupted in transit)",
    "TOOLONG": f"the line was longer than {LINE_MAX} characters",
    "CHAR": "the line held a non-printable byte",
    "UNKNOWN": "unknown command",
    "ARGS": "wrong arguments (see the usage in the message)",
    "RANGE": "a number or selection out of range",
    "BUSY": "not possible now (strobe running or a trigger pulse in progress)",
}
#: Codes whose reply id is ``-``: the line's integrity could not be trusted, so the host resends.
UNTRUSTED_CODES = {"ID", "CRC", "TOOLONG", "CHAR"}


class ProtocolError(ValueError):
    """A received line that is not valid protocol (bad checksum, malformed)."""


def crc8(data: bytes) -> int:
    """CRC-8, polynomial x^8+x^2+x+1 (0x07), initial value 0 (avr-libc ``_crc8_ccitt_update``)."""
    crc = 0
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x07) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc


def frame(text: str) -> bytes:
    """``text`` + ``*HH`` + newline, as bytes (ASCII)."""
    raw = text.encode("ascii")
    return raw + b"*%02X\n" % crc8(raw)


# -- selections -----------------------------------------------------------------------------
Selection = Union[str, int, Iterable[int], None]


def format_selection(sel: Selection, n: int, allow_none: bool = False) -> str:
    """``"all"``/``None``-aware selection → ``ALL``, ``NONE`` or ``"1,3,5"`` (1-based numbers)."""
    if sel is None or (isinstance(sel, str) and sel.strip().lower() == "none"):
        if allow_none:
            return "NONE"
        raise ValueError("selection must not be empty")
    if isinstance(sel, str):
        s = sel.strip().lower()
        if s == "all":
            return "ALL"
        try:
            numbers = [int(x) for x in s.split(",") if x.strip()]
        except ValueError:
            raise ValueError(f"selection {sel!r}: expected 'all' or numbers like 1,3,5") from None
    elif isinstance(sel, int):
        numbers = [sel]
    else:
        numbers = [int(x) for x in sel]
    if not numbers:
        if allow_none:
            return "NONE"
        raise ValueError("selection must not be empty")
    bad = [x for x in numbers if not 1 <= x <= n]
    if bad:
        raise ValueError(f"selection {bad}: numbers must be 1..{n}")
    numbers = sorted(set(numbers))
    if len(numbers) == n:
        return "ALL"
    return ",".join(str(x) for x in numbers)


def mask_to_numbers(mask: int, n: int) -> list[int]:
    """Bit mask (bit i = item i+1) → sorted 1-based numbers."""
    return [i + 1 for i in range(n) if mask >> i & 1]


def numbers_to_mask(numbers: Iterable[int]) -> int:
    m = 0
    for x in numbers:
        m |= 1 << (int(x) - 1)
    return m


# -- commands -------------------------------------------------------------------------------
@dataclass(frozen=True)
class Command:
    """One request without its id. ``mutating`` commands change the rig's outputs."""

    text: str
    mutating: bool = True

    def encode(self, request_id: int) -> bytes:
        if not 1 <= request_id <= 65535:
            raise ValueError(f"request id {request_id} must be 1..65535")
        line = frame(f"{request_id} {self.text}")
        if len(line) - 1 > LINE_MAX:  # newline not counted
            raise ValueError(f"request {self.text!r} is longer than {LINE_MAX} characters")
        return line

    @property
    def verb(self) -> str:
        return self.text.split(" ", 1)[0]


def _int_in(name: str, value, lo: int, hi: int, unit: str) -> int:
    try:
        iv = int(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be an integer number of {unit}, got {value!r}") from None
    if iv != value and not (isinstance(value, float) and value.is_integer()):
        raise ValueError(f"{name} must be a whole number of {unit}, got {value!r}")
    if not lo <= iv <= hi:
        raise ValueError(f"{name} = {iv} {unit} is out of range {lo}..{hi} {unit}")
    return iv


def hello() -> Command:
    return Command("HELLO", mutating=False)


def ping() -> Command:
    return Command("PING", mutating=False)


def status() -> Command:
    return Command("STATUS", mutating=False)


def light(sel: Selection, on: bool) -> Command:
    """Panels ``sel`` (1..9, ``"all"``) on or off."""
    return Command(f"LIGHT {format_selection(sel, N_PANELS)} {'ON' if on else 'OFF'}")


@dataclass(frozen=True)
class StrobePlan:
    """How the firmware's Timer1 realises a strobe setting (all times in ns)."""

    period_ns: int
    width_ns: int
    phase_ns: int
    tick_ns: int

    @property
    def frequency_hz(self) -> float:
        return 1e9 / self.period_ns


def plan_strobe(freq_mhz: int, width_us: int, phase_us: int = 0) -> StrobePlan:
    """Validate a strobe setting exactly as the firmware does and return its realisation.

    ``freq_mhz``: frequency in millihertz (1000..200000); ``width_us``: pulse width in µs
    (10 .. half the period); ``phase_us``: delay of the first pulse after START, µs
    (0 .. period-1; realised as at least 2 timer ticks). Raises ValueError with the range.
    """
    f = _int_in("freq_mhz", freq_mhz, FREQ_MHZ_MIN, FREQ_MHZ_MAX, "mHz")
    for k, per_s in enumerate(TIMER_TICKS_PER_S_X1000):
        ticks = (per_s + f // 2) // f
        if ticks <= 65536:
            break
    tick = TIMER_TICK_NS[k]
    period_us = ticks * tick // 1000
    w = _int_in("width_us", width_us, WIDTH_US_MIN, period_us // 2, "µs")
    p = _int_in("phase_us", phase_us, 0, period_us - 1, "µs")
    wt = max(1, (w * 1000 + tick // 2) // tick)
    pt = max(2, (p * 1000 + tick // 2) // tick)
    return StrobePlan(period_ns=ticks * tick, width_ns=wt * tick, phase_ns=pt * tick, tick_ns=tick)


def strobe_cfg(freq_hz: float, width_us: int, phase_us: int = 0, count: int = 0) -> Command:
    """Configure the strobe: ``freq_hz`` (1-200 Hz, sent in mHz), pulse ``width_us`` (µs),
    ``phase_us`` (µs from START to the first pulse), ``count`` pulses (0 = until STOP)."""
    try:
        freq_mhz = int(round(float(freq_hz) * 1000))
    except (TypeError, ValueError):
        raise ValueError(f"strobe frequency must be a number of Hz, got {freq_hz!r}") from None
    plan_strobe(freq_mhz, width_us, phase_us)
    n = _int_in("count", count, 0, COUNT_MAX, "pulses")
    return Command(f"STROBE CFG {freq_mhz} {int(width_us)} {int(phase_us)} {n}")


def strobe_start() -> Command:
    return Command("STROBE START")


def strobe_stop() -> Command:
    return Command("STROBE STOP")


def rec_start(sel: Selection = "all") -> Command:
    """Start recording on cameras ``sel`` (1..8): pulses only those not already recording."""
    return Command(f"REC START {format_selection(sel, N_CAMERAS)}")


def rec_stop(sel: Selection = "all") -> Command:
    """Stop recording on cameras ``sel``: pulses only those recording."""
    return Command(f"REC STOP {format_selection(sel, N_CAMERAS)}")


def trig_shape(sel: Selection, width_ms: int, active_high: bool = True) -> Command:
    """Trigger pulse of cameras ``sel``: ``width_ms`` (1..2000 ms) and polarity."""
    w = _int_in("width_ms", width_ms, TRIG_WIDTH_MS_MIN, TRIG_WIDTH_MS_MAX, "ms")
    return Command(f"TRIG SHAPE {format_selection(sel, N_CAMERAS)} {w} {'HIGH' if active_high else 'LOW'}")


def trig_fire(sel: Selection) -> Command:
    """One trigger pulse on cameras ``sel`` without changing the recorded state (resync)."""
    return Command(f"TRIG FIRE {format_selection(sel, N_CAMERAS)}")


def trig_get() -> Command:
    return Command("TRIG GET", mutating=False)


def wdog(timeout_ms: int) -> Command:
    """Host watchdog: ``timeout_ms`` of host silence (0 = off, else 100..60000 ms) → safe state."""
    ms = int(timeout_ms)
    if ms != 0:
        _int_in("watchdog timeout", ms, WDOG_MS_MIN, WDOG_MS_MAX, "ms")
    return Command(f"WDOG {ms}")


def safe_lights(sel: Selection) -> Command:
    """Panels lit in the safe state (``None``/``"none"`` = all dark)."""
    return Command(f"SAFE LIGHTS {format_selection(sel, N_PANELS, allow_none=True)}")


def safe_now() -> Command:
    return Command("SAFE NOW")


def reset() -> Command:
    return Command("RESET")


# -- received lines ------------------------------------------------------------------------
@dataclass(frozen=True)
class Reply:
    """``request_id`` is None for ``-`` replies (the firmware could not trust the line)."""

    request_id: int | None
    ok: bool
    fields: dict[str, str] = field(default_factory=dict)
    code: str = ""
    message: str = ""
    raw: str = ""

    def int(self, key: str) -> int:
        return parse_int(self.fields[key])


@dataclass(frozen=True)
class Event:
    """An asynchronous event, e.g. ``STROBE ON``, ``TRIG``, ``WDOG``, ``SAFE``, ``BOOT``."""

    name: str
    fields: dict[str, str] = field(default_factory=dict)
    raw: str = ""

    @property
    def t_us(self) -> int | None:
        return parse_int(self.fields["t"]) if "t" in self.fields else None


_FIELD = re.compile(r"^([a-z_]+)=(\S*)$")


def parse_int(text: str) -> int:
    """Decimal or ``0x`` hex integer."""
    return int(text, 16) if text.lower().startswith("0x") else int(text)


def _fields(tokens: list[str], line: str) -> dict[str, str]:
    out = {}
    for tok in tokens:
        m = _FIELD.match(tok)
        if not m:
            raise ProtocolError(f"malformed field {tok!r} in {line!r}")
        out[m.group(1)] = m.group(2)
    return out


def parse_line(raw: bytes | str) -> Reply | Event:
    """Parse one received line (with or without its newline). Raises :class:`ProtocolError`."""
    if isinstance(raw, bytes):
        try:
            text = raw.decode("ascii")
        except UnicodeDecodeError:
            raise ProtocolError(f"non-ASCII bytes in {raw!r}") from None
    else:
        text = raw
    text = text.rstrip("\r\n")
    body, star, hh = text.rpartition("*")
    if not star or len(hh) != 2:
        raise ProtocolError(f"missing checksum in {text!r}")
    try:
        want = int(hh, 16)
    except ValueError:
        raise ProtocolError(f"malformed checksum in {text!r}") from None
    if crc8(body.encode("ascii")) != want:
        raise ProtocolError(f"checksum mismatch in {text!r}")
    tokens = body.split(" ")
    if not tokens or not tokens[0]:
        raise ProtocolError(f"empty line {text!r}")
    if tokens[0] == "!":
        name_parts = []
        rest = tokens[1:]
        while rest and "=" not in rest[0]:
            name_parts.append(rest.pop(0))
        if not name_parts:
            raise ProtocolError(f"event without a name: {text!r}")
        return Event(" ".join(name_parts), _fields(rest, text), body)
    if tokens[0] == "-":
        rid = None
    else:
        if not tokens[0].isdigit():
            raise ProtocolError(f"reply without an id: {text!r}")
        rid = int(tokens[0])
    if len(tokens) < 2 or tokens[1] not in ("OK", "ERR"):
        raise ProtocolError(f"reply is neither OK nor ERR: {text!r}")
    if tokens[1] == "OK":
        return Reply(rid, True, _fields(tokens[2:], text), raw=body)
    if len(tokens) < 3:
        raise ProtocolError(f"ERR without a code: {text!r}")
    return Reply(rid, False, {}, tokens[2], " ".join(tokens[3:]), raw=body)


# -- typed views of replies ----------------------------------------------------------------
@dataclass(frozen=True)
class Hello:
    """The handshake: protocol and firmware versions, board, and the pin map."""

    proto: int
    fw: str
    board: str
    mcu: str
    f_cpu: int
    panels: int
    cameras: int
    strobe_pin: str
    panel_pins: tuple[str, ...]
    camera_pins: tuple[str, ...]

    @classmethod
    def from_reply(cls, reply: Reply) -> "Hello":
        f = reply.fields
        try:
            return cls(int(f["proto"]), f["fw"], f["board"], f["mcu"], int(f["f_cpu"]),
                       int(f["panels"]), int(f["cameras"]), f["strobe"],
                       tuple(f["panel_pins"].split(",")), tuple(f["cam_pins"].split(",")))
        except (KeyError, ValueError) as exc:
            raise ProtocolError(f"incomplete HELLO reply {reply.raw!r}: {exc}") from None


@dataclass(frozen=True)
class RigStatus:
    """The rig's state as the firmware reports it (STATUS). Masks: bit i = panel/camera i+1."""

    lights: int
    strobe_running: bool
    pulses: int
    freq_mhz: int
    width_us: int
    phase_us: int
    count: int
    recording: int
    triggering: int
    wdog_ms: int
    wdog: str
    safe_lights: int
    t_us: int

    @classmethod
    def from_reply(cls, reply: Reply) -> "RigStatus":
        f = reply.fields
        try:
            return cls(parse_int(f["lights"]), f["strobe"] == "1", int(f["pulses"]),
                       int(f["freq_mhz"]), int(f["width_us"]), int(f["phase_us"]), int(f["count"]),
                       parse_int(f["rec"]), parse_int(f["trig"]), int(f["wdog_ms"]), f["wdog"],
                       parse_int(f["safe"]), int(f["t"]))
        except (KeyError, ValueError) as exc:
            raise ProtocolError(f"incomplete STATUS reply {reply.raw!r}: {exc}") from None

    def light_on(self, panel: int) -> bool:
        return bool(self.lights >> (panel - 1) & 1)

    def camera_recording(self, camera: int) -> bool:
        return bool(self.recording >> (camera - 1) & 1)

    @property
    def freq_hz(self) -> float:
        return self.freq_mhz / 1000.0

    def to_dict(self) -> dict:
        return {
            "lights": mask_to_numbers(self.lights, N_PANELS),
            "strobe": {"running": self.strobe_running, "pulses": self.pulses,
                       "freq_hz": self.freq_hz, "width_us": self.width_us,
                       "phase_us": self.phase_us, "count": self.count},
            "recording": mask_to_numbers(self.recording, N_CAMERAS),
            "triggering": mask_to_numbers(self.triggering, N_CAMERAS),
            "watchdog": {"timeout_ms": self.wdog_ms, "state": self.wdog},
            "safe_lights": mask_to_numbers(self.safe_lights, N_PANELS),
            "device_t_us": self.t_us,
        }
