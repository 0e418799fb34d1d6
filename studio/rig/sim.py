"""``sim://NAME``: an in-process emulator of the rig firmware, with injectable faults.

:class:`SimFirmware` is a Python model of ``resources/firmware/rigctl`` speaking the same protocol
(same commands, limits, error codes and messages; ``tests/rig/test_conformance.py`` runs one
script against both). :class:`SimDevice` puts it behind a virtual USB cable that can add reply
latency, drop bytes, inject garbage and be unplugged and plugged back. Opening
``serial.serial_for_url("sim://NAME?latency_ms=5&drop=0.01&garbage=0.02&seed=1")`` reaches the
device named NAME (created on first use and kept, so a re-open after an unplug finds the same
board); :func:`device` returns it for fault control from tests or demos.

No thread runs inside the emulator: its timers (trigger pulse ends, counted strobes, the host
watchdog) are evaluated, in time order, whenever the port is read or written or the device is
inspected, so the model is deterministic for a given sequence of calls and clock values.

Times: ``clock`` is in seconds (``time.monotonic`` by default); device times ``t`` are µs.
"""

from __future__ import annotations

import random
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Callable

from studio.rig import protocol as P

FW_VERSION = "1.0.0-sim"
PIN_MAP = ("strobe=D9 panel_pins=D2,D3,D4,D5,D6,D7,D8,D10,D13 "
           "cam_pins=A0,A1,A2,A3,A4,A5,D11,D12")


class _Err(Exception):
    def __init__(self, code: str, message: str):
        super().__init__(message)
        self.code, self.message = code, message


def _sel_error(n: int, allow_none: bool, code: str) -> _Err:
    none = ", NONE" if allow_none else ""
    return _Err(code, f"selection must be ALL{none} or numbers 1..{n} separated by commas")


def _parse_sel(text: str, n: int, allow_none: bool = False) -> int:
    up = text.upper()
    if up == "ALL":
        return (1 << n) - 1
    if allow_none and up == "NONE":
        return 0
    mask = 0
    for part in text.split(","):
        if part == "":
            raise _sel_error(n, allow_none, "RANGE")
        if not (part.isascii() and part.isdigit()) or len(part) > 3:
            raise _sel_error(n, allow_none, "ARGS")
        v = int(part)
        if not 1 <= v <= n:
            raise _sel_error(n, allow_none, "RANGE")
        mask |= 1 << (v - 1)
    return mask


def _read_only(tokens: list[str]) -> bool:
    """Queries may be sent without a checksum; anything that changes the rig may not."""
    verb = tokens[1].upper()
    sub = tokens[2].upper() if len(tokens) >= 3 else ""
    return verb in ("PING", "HELLO", "STATUS") or (verb == "TRIG" and sub == "GET")


def _parse_u32(text: str) -> int | None:
    if not text.isdigit() or not text.isascii() or len(text) > 10 or int(text) > 0xFFFFFFFF:
        return None
    return int(text)


@dataclass
class _Strobe:
    freq_mhz: int = 60000
    width_us: int = 1000
    phase_us: int = 0
    count: int = 0
    period_ns: int = 16666500
    width_ns: int = 1000000
    phase_ns: int = 1000
    running: bool = False
    start_s: float = 0.0
    pulses_at_stop: int = 0


class SimFirmware:
    """The firmware's behaviour, byte for byte on the wire (times from ``clock``, seconds)."""

    def __init__(self, clock: Callable[[], float] = time.monotonic):
        self.clock = clock
        self.t0 = clock()
        self.out: list[bytes] = []  # framed lines for the host, in order
        self.executed: list[tuple[int, str]] = []  # (id, request text) actually executed
        self._line = bytearray()
        self._overflow = self._badchar = False
        self._cache: tuple[int, int, bytes] | None = None
        self.rec = 0
        self._defaults()
        self.last_host = self.clock()
        self._event("BOOT", self.t0, f"proto={P.PROTOCOL_VERSION} fw={FW_VERSION} mcusr=0x01")

    # -- state -----------------------------------------------------------------------------
    def _defaults(self) -> None:
        self.lights = 0
        self.safe = 0
        self.pulse_end: dict[int, float] = {}  # camera index -> end time (s)
        self.active_low = 0
        self.trig_width_ms = [100] * P.N_CAMERAS
        self.strobe = _Strobe()
        self.wdog_ms = 0
        self.wdog_state = "off"

    @property
    def pulsing(self) -> int:
        m = 0
        for i in self.pulse_end:
            m |= 1 << i
        return m

    def us(self, t: float) -> int:
        return int(round((t - self.t0) * 1e6)) & 0xFFFFFFFF

    def pulses(self, t: float) -> int:
        s = self.strobe
        if not s.running:
            return s.pulses_at_stop
        elapsed_ns = (t - s.start_s) * 1e9 - s.phase_ns - s.width_ns
        n = 0 if elapsed_ns < 0 else int(elapsed_ns // s.period_ns) + 1
        return min(n, s.count) if s.count else n

    # -- output ----------------------------------------------------------------------------
    def _event(self, name: str, t: float, rest: str = "") -> None:
        self.out.append(P.frame(f"! {name} t={self.us(t)}" + (f" {rest}" if rest else "")))

    # -- timers ----------------------------------------------------------------------------
    def advance(self, now: float | None = None) -> None:
        """Run every timer due by ``now`` (pulse ends, counted strobe end, host watchdog)."""
        now = self.clock() if now is None else now
        while True:
            due: list[tuple[float, str]] = []
            if self.pulse_end:
                due.append((min(self.pulse_end.values()), "pulse"))
            s = self.strobe
            if s.running and s.count:
                end = s.start_s + (s.phase_ns + s.width_ns + (s.count - 1) * s.period_ns) / 1e9
                due.append((end, "count"))
            if self.wdog_state == "armed":
                due.append((self.last_host + self.wdog_ms / 1000.0 + 0.001, "wdog"))
            due = [d for d in due if d[0] <= now]
            if not due:
                return
            t, what = min(due)
            if what == "pulse":
                for i in [i for i, e in self.pulse_end.items() if e <= t]:
                    del self.pulse_end[i]
            elif what == "count":
                s.pulses_at_stop = s.count
                s.running = False
                self._event("STROBE OFF", t, f"pulses={s.count} reason=count")
            else:
                self.wdog_state = "tripped"
                self._event("WDOG", t, f"silent_ms={int((t - self.last_host) * 1000)}")
                self._go_safe(t, "wdog")

    def _strobe_stop(self, t: float) -> bool:
        s = self.strobe
        if not s.running:
            return False
        s.pulses_at_stop = self.pulses(t)
        s.running = False
        return True

    def _go_safe(self, t: float, reason: str) -> None:
        if self._strobe_stop(t):
            self._event("STROBE OFF", t, f"pulses={self.strobe.pulses_at_stop} reason={reason}")
        self.lights = self.safe
        self.pulse_end.clear()
        self._event("SAFE", t, f"reason={reason} lights=0x{self.lights:03X}")

    # -- input -----------------------------------------------------------------------------
    def receive(self, data: bytes, now: float | None = None) -> None:
        """Bytes from the host, processed as the firmware's serial loop does."""
        now = self.clock() if now is None else now
        self.advance(now)
        for b in data:
            if b == 0x0A:
                self._handle(now)
                self._line.clear()
                self._overflow = self._badchar = False
            elif b == 0x0D:
                continue
            else:
                if b < 0x20 or b > 0x7E:
                    self._badchar = True
                if len(self._line) < P.LINE_MAX:
                    self._line.append(b)
                else:
                    self._overflow = True

    def _reply(self, text: str) -> bytes:
        line = P.frame(text)
        self.out.append(line)
        return line

    def _handle(self, now: float) -> None:
        if self._overflow:
            self._reply("- ERR TOOLONG line longer than 64 characters")
            return
        if self._badchar:
            self._reply("- ERR CHAR non-printable character in line")
            return
        raw = bytes(self._line)
        star = raw.find(b"*")
        has_crc = star >= 0
        if star >= 0:
            hh = raw[star + 1:]
            if star != len(raw) - 3 or not all(c in b"0123456789abcdefABCDEF" for c in hh):
                self._reply("- ERR CRC malformed checksum (expected *HH at the end)")
                return
            raw = raw[:star]
            if P.crc8(raw) != int(hh, 16):
                self._reply("- ERR CRC checksum mismatch")
                return
        content_crc = P.crc8(raw)
        text = raw.decode("ascii")
        tokens = [t for t in text.split(" ") if t]
        if not tokens:
            return
        rid = _parse_u32(tokens[0])
        if rid is None or not 1 <= rid <= 65535:
            self._reply("- ERR ID a request starts with its id, 1..65535 (e.g. 1 HELLO)")
            return
        if not has_crc and len(tokens) >= 2 and not _read_only(tokens):
            self._reply("- ERR CRC checksum required for commands that change the rig (append *HH)")
            return
        self.last_host = now
        if self.wdog_state == "tripped":
            self.wdog_state = "armed"
        if self._cache and self._cache[0] == rid and self._cache[1] == content_crc:
            self.out.append(self._cache[2])  # a resent request: same reply, not executed again
            return
        if len(tokens) > 8:
            reply = f"{rid} ERR ARGS too many arguments"
            pending: list[bytes] = []
        elif len(tokens) < 2:
            reply = f"{rid} ERR ARGS missing command after the request id"
            pending = []
        else:
            try:
                reply_fields, pending_events = self._execute(tokens, now)
                reply = f"{rid} OK" + (f" {reply_fields}" if reply_fields else "")
                self.executed.append((rid, " ".join(tokens[1:])))
                pending = [P.frame(e) for e in pending_events]
            except _Err as err:
                reply = f"{rid} ERR {err.code} {err.message}"
                pending = []
        # events raised while executing (e.g. the STROBE OFF of a RESET) went out before the
        # reply, as in the firmware; `pending` ones follow it
        line = P.frame(reply)
        self.out.append(line)
        self.out.extend(pending)
        self._cache = (rid, content_crc, line)

    def _want(self, tokens: list[str], n: int, usage: str) -> None:
        if len(tokens) != n:
            raise _Err("ARGS", usage)

    def _execute(self, tok: list[str], now: float) -> tuple[str, list[str]]:
        verb = tok[1].upper()
        us = self.us(now)
        s = self.strobe
        if verb == "PING":
            self._want(tok, 2, "usage: PING")
            return f"t={us}", []
        if verb == "HELLO":
            self._want(tok, 2, "usage: HELLO")
            return (f"proto={P.PROTOCOL_VERSION} fw={FW_VERSION} board=uno mcu=atmega328p "
                    f"f_cpu=16000000 panels={P.N_PANELS} cameras={P.N_CAMERAS} {PIN_MAP}"), []
        if verb == "STATUS":
            self._want(tok, 2, "usage: STATUS")
            return (f"lights=0x{self.lights:03X} strobe={int(s.running)} pulses={self.pulses(now)} "
                    f"freq_mhz={s.freq_mhz} width_us={s.width_us} phase_us={s.phase_us} "
                    f"count={s.count} rec=0x{self.rec:02X} trig=0x{self.pulsing:02X} "
                    f"wdog_ms={self.wdog_ms} wdog={self.wdog_state} safe=0x{self.safe:03X} "
                    f"t={us}"), []
        if verb == "LIGHT":
            usage = "usage: LIGHT <ALL|n[,n...]> ON|OFF"
            self._want(tok, 4, usage)
            sel = _parse_sel(tok[2], P.N_PANELS)
            if tok[3].upper() == "ON":
                self.lights |= sel
            elif tok[3].upper() == "OFF":
                self.lights &= ~sel
            else:
                raise _Err("ARGS", usage)
            return f"lights=0x{self.lights:03X}", []
        if verb == "STROBE":
            sub = tok[2].upper() if len(tok) >= 3 else ""
            if sub == "CFG":
                self._want(tok, 7, "usage: STROBE CFG <freq_mhz> <width_us> <phase_us> <count>")
                vals = [_parse_u32(x) for x in tok[3:7]]
                if any(v is None for v in vals):
                    raise _Err("ARGS", "STROBE CFG takes four unsigned integers")
                if s.running:
                    raise _Err("BUSY", "stop the strobe before changing it")
                f, w, p, n = vals
                if not P.FREQ_MHZ_MIN <= f <= P.FREQ_MHZ_MAX:
                    raise _Err("RANGE", "freq_mhz must be 1000..200000 (1-200 Hz)")
                if n > P.COUNT_MAX:
                    raise _Err("RANGE", "count must be 0..1000000 (0 = until STOP)")
                for k, per_s in enumerate(P.TIMER_TICKS_PER_S_X1000):
                    ticks = (per_s + f // 2) // f
                    if ticks <= 65536:
                        break
                tick = P.TIMER_TICK_NS[k]
                period_us = ticks * tick // 1000
                if w < P.WIDTH_US_MIN or w > period_us // 2:
                    raise _Err("RANGE", f"width_us must be 10..{period_us // 2} (half the period) "
                                        "at this frequency")
                if p >= period_us:
                    raise _Err("RANGE", f"phase_us must be 0..{period_us - 1} (less than one period)")
                plan = P.plan_strobe(f, w, p)
                self.strobe = _Strobe(f, w, p, n, plan.period_ns, plan.width_ns, plan.phase_ns)
                return (f"period_ns={plan.period_ns} width_ns={plan.width_ns} "
                        f"phase_ns={plan.phase_ns} count={n}"), []
            if sub == "START" and len(tok) == 3:
                if s.running:
                    return "strobe=1 already=1", []
                s.running, s.start_s, s.pulses_at_stop = True, now, 0
                return f"strobe=1 t={us}", [
                    f"! STROBE ON t={us} period_ns={s.period_ns} width_ns={s.width_ns} "
                    f"phase_ns={s.phase_ns} count={s.count}"]
            if sub == "STOP" and len(tok) == 3:
                if not self._strobe_stop(now):
                    return f"strobe=0 pulses={s.pulses_at_stop} already=1", []
                return f"strobe=0 pulses={s.pulses_at_stop}", [
                    f"! STROBE OFF t={us} pulses={s.pulses_at_stop} reason=cmd"]
            raise _Err("ARGS", "usage: STROBE CFG <freq_mhz> <width_us> <phase_us> <count> | START | STOP")
        if verb == "REC":
            sub = tok[2].upper() if len(tok) >= 3 else ""
            if sub not in ("START", "STOP"):
                raise _Err("ARGS", "usage: REC START|STOP <ALL|n[,n...]>")
            self._want(tok, 4, "usage: REC START|STOP <ALL|n[,n...]>")
            sel = _parse_sel(tok[3], P.N_CAMERAS)
            change = sel & ~self.rec if sub == "START" else sel & self.rec
            if change & self.pulsing:
                raise _Err("BUSY", "a trigger pulse of that camera is still in progress")
            events = []
            if change:
                self._fire(change, now)
                self.rec = self.rec | change if sub == "START" else self.rec & ~change
                events.append(f"! TRIG t={us} fired=0x{change:02X} rec=0x{self.rec:02X}")
            return f"rec=0x{self.rec:02X} fired=0x{change:02X} t={us}", events
        if verb == "TRIG":
            sub = tok[2].upper() if len(tok) >= 3 else ""
            if sub == "SHAPE":
                usage = "usage: TRIG SHAPE <ALL|n[,n...]> <width_ms> HIGH|LOW"
                self._want(tok, 6, usage)
                sel = _parse_sel(tok[3], P.N_CAMERAS)
                w = _parse_u32(tok[4])
                pol = tok[5].upper()
                if w is None or pol not in ("HIGH", "LOW"):
                    raise _Err("ARGS", usage)
                if not P.TRIG_WIDTH_MS_MIN <= w <= P.TRIG_WIDTH_MS_MAX:
                    raise _Err("RANGE", "width_ms must be 1..2000")
                if sel & self.pulsing:
                    raise _Err("BUSY", "a trigger pulse of that camera is still in progress")
                for i in range(P.N_CAMERAS):
                    if sel >> i & 1:
                        self.trig_width_ms[i] = w
                        if pol == "LOW":
                            self.active_low |= 1 << i
                        else:
                            self.active_low &= ~(1 << i)
                return f"low=0x{self.active_low:02X}", []
            if sub == "FIRE":
                self._want(tok, 4, "usage: TRIG FIRE <ALL|n[,n...]>")
                sel = _parse_sel(tok[3], P.N_CAMERAS)
                if sel & self.pulsing:
                    raise _Err("BUSY", "a trigger pulse of that camera is still in progress")
                self._fire(sel, now)
                return f"fired=0x{sel:02X} t={us}", [
                    f"! TRIG t={us} fired=0x{sel:02X} rec=0x{self.rec:02X}"]
            if sub == "GET" and len(tok) == 3:
                return (f"width_ms={','.join(str(w) for w in self.trig_width_ms)} "
                        f"low=0x{self.active_low:02X}"), []
            raise _Err("ARGS", "usage: TRIG SHAPE <sel> <width_ms> HIGH|LOW | FIRE <sel> | GET")
        if verb == "WDOG":
            usage = "usage: WDOG <timeout_ms> (0 = off)"
            self._want(tok, 3, usage)
            ms = _parse_u32(tok[2])
            if ms is None:
                raise _Err("ARGS", usage)
            if ms != 0 and not P.WDOG_MS_MIN <= ms <= P.WDOG_MS_MAX:
                raise _Err("RANGE", "timeout_ms must be 0 (off) or 100..60000")
            self.wdog_ms = ms
            self.wdog_state = "armed" if ms else "off"
            return f"wdog_ms={ms}", []
        if verb == "SAFE":
            sub = tok[2].upper() if len(tok) >= 3 else ""
            if sub == "NOW" and len(tok) == 3:
                self._go_safe(now, "cmd")
                return f"lights=0x{self.lights:03X}", []
            if sub == "LIGHTS" and len(tok) == 4:
                self.safe = _parse_sel(tok[3], P.N_PANELS, allow_none=True)
                return f"safe=0x{self.safe:03X}", []
            raise _Err("ARGS", "usage: SAFE NOW | SAFE LIGHTS <ALL|NONE|n[,n...]>")
        if verb == "RESET":
            self._want(tok, 2, "usage: RESET")
            if self._strobe_stop(now):
                self._event("STROBE OFF", now, f"pulses={self.strobe.pulses_at_stop} reason=reset")
            self._defaults()
            return f"rec=0x{self.rec:02X}", [f"! RESET t={us}"]
        raise _Err("UNKNOWN", "unknown command (try HELLO)")

    def _fire(self, mask: int, now: float) -> None:
        for i in range(P.N_CAMERAS):
            if mask >> i & 1:
                self.pulse_end[i] = now + self.trig_width_ms[i] / 1000.0


# -- the virtual cable ------------------------------------------------------------------------
@dataclass
class Faults:
    """Faults on the virtual cable. Probabilities are per byte (drop) or per line (garbage)."""

    latency_s: float = 0.0  # added to every byte from the device, seconds
    drop: float = 0.0  # probability that a byte (either direction) is lost
    garbage: float = 0.0  # probability that random bytes are injected before a device line
    stats: dict = field(default_factory=lambda: {"dropped": 0, "garbage": 0})


class SimDevice:
    """One emulated board behind a virtual USB cable (thread-safe)."""

    def __init__(self, name: str, clock: Callable[[], float] = time.monotonic,
                 reset_on_unplug: bool = True, seed: int | None = None):
        self.name = name
        self.clock = clock
        self.reset_on_unplug = reset_on_unplug
        self.faults = Faults()
        self.rng = random.Random(seed)
        self.cond = threading.Condition()
        self.plugged = True
        self.generation = 0  # bumped by unplug: ports opened before it are dead
        self.firmware = SimFirmware(clock)
        self.executed_history: list[tuple[int, str]] = []  # across power cycles
        self._to_host: deque[tuple[float, int]] = deque()  # (release time s, byte)
        self._taken = 0  # firmware.out lines already moved to _to_host

    # -- fault control ---------------------------------------------------------------------
    def unplug(self) -> None:
        """Pull the cable: open ports fail, new opens fail until :meth:`plug`."""
        with self.cond:
            self.plugged = False
            self.generation += 1
            self._to_host.clear()
            self.cond.notify_all()

    def plug(self) -> None:
        """Plug the cable back. A USB-powered board (``reset_on_unplug``) boots afresh."""
        with self.cond:
            if self.reset_on_unplug:
                self.executed_history += self.firmware.executed
                self.firmware = SimFirmware(self.clock)
                self._taken = 0
            self.plugged = True
            self.cond.notify_all()

    @property
    def executed(self) -> list[tuple[int, str]]:
        """Every request executed (not replayed) since the device was made, in order."""
        with self.cond:
            return self.executed_history + list(self.firmware.executed)

    # -- called by the port (under the lock) -----------------------------------------------
    def _pump(self, now: float) -> None:
        fw = self.firmware
        fw.advance(now)
        f = self.faults
        while self._taken < len(fw.out):
            line = fw.out[self._taken]
            self._taken += 1
            if f.garbage and self.rng.random() < f.garbage:
                junk = bytes(self.rng.randrange(256) for _ in range(self.rng.randint(1, 12)))
                f.stats["garbage"] += 1
                line = junk + line
            for b in line:
                if f.drop and self.rng.random() < f.drop:
                    f.stats["dropped"] += 1
                    continue
                self._to_host.append((now + f.latency_s, b))
        if len(fw.out) > 4096:  # keep memory bounded on long demos
            del fw.out[: self._taken]
            self._taken = 0

    def host_write(self, data: bytes) -> None:
        now = self.clock()
        if self.faults.drop:
            kept = bytearray()
            for b in data:
                if self.rng.random() < self.faults.drop:
                    self.faults.stats["dropped"] += 1
                else:
                    kept.append(b)
            data = bytes(kept)
        self.firmware.receive(data, now)
        self._pump(now)
        self.cond.notify_all()

    def ready_bytes(self, now: float) -> int:
        self._pump(now)
        n = 0
        for t, _ in self._to_host:
            if t > now:
                break
            n += 1
        return n

    def take(self, n: int, now: float) -> bytes:
        out = bytearray()
        while self._to_host and len(out) < n and self._to_host[0][0] <= now:
            out.append(self._to_host.popleft()[1])
        return bytes(out)

    def next_release(self) -> float | None:
        return self._to_host[0][0] if self._to_host else None

    def snapshot(self) -> dict:
        """The emulated board's state now (for tests and demos)."""
        with self.cond:
            now = self.clock()
            self._pump(now)
            fw = self.firmware
            return {"lights": fw.lights, "rec": fw.rec, "strobe": fw.strobe.running,
                    "pulses": fw.pulses(now), "wdog": fw.wdog_state, "plugged": self.plugged,
                    "trig": fw.pulsing}


_devices: dict[str, SimDevice] = {}
_devices_lock = threading.Lock()


def device(name: str = "rig", **kwargs) -> SimDevice:
    """The emulated board ``sim://name`` (created with ``kwargs`` on first use)."""
    with _devices_lock:
        dev = _devices.get(name)
        if dev is None:
            dev = _devices[name] = SimDevice(name, **kwargs)
        return dev


def forget(name: str) -> None:
    """Drop the emulated board ``name`` (the next ``sim://name`` boots a fresh one)."""
    with _devices_lock:
        _devices.pop(name, None)


def register() -> None:
    """Make ``sim://`` URLs known to ``serial.serial_for_url`` (idempotent)."""
    import serial

    pkg = "studio.rig.urlhandler"
    if pkg not in serial.protocol_handler_packages:
        serial.protocol_handler_packages.append(pkg)
