"""The virtual shoot's rig log: the rig firmware model driven on a simulated clock.

A real shoot's rig log is written by :class:`studio.rig.client.RigClient` while it drives the
controller. Here the same firmware model the emulator uses (:class:`studio.rig.sim.SimFirmware`)
is driven with the same command sequence as the client (handshake, watchdog heartbeats every
0.5 s, ``start_take``: strobe on then record all; ``stop_take``: record stop then strobe off), on
a simulated clock, and every request, reply, event, state change and take boundary is written by
:class:`studio.rig.riglog.RigLog` — so synthetic logs are byte-for-byte in the real format and
carry the device times (µs) the session's strobe timing comes from.

Clocks: *rig time* ``s`` is seconds since the virtual shoot began. The host wall clock is
``epoch + s`` and the host monotonic clock ``mono0 + s``; the device clock is µs since the
firmware booted (at rig time 0). Bytes take 10 bits at 115,200 baud on the wire.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from studio.rig import protocol as P
from studio.rig.riglog import RigLog
from studio.rig.sim import SimFirmware

__all__ = ["VirtualHost", "TakeTiming"]

BYTE_S = 10.0 / 115200.0       # one byte on the wire (8N1)
HEARTBEAT_S = 0.5              # the client's idle STATUS period
FIRMWARE_S = 0.0002            # firmware time to parse and execute one line


@dataclass
class TakeTiming:
    """What the log says about one recording (all in rig time, seconds)."""

    name: str
    expression: str
    start: float                    # host time of the take's start record (rig time)
    stop: float
    trigger: float                  # REC START trigger edges (device t of the TRIG event)
    stop_trigger: float
    strobe_on: float | None         # STROBE ON event time (None for steady light)
    period_s: float | None          # realised flash period
    width_s: float | None
    phase_s: float | None
    strobe_off: float | None = None  # STROBE OFF (rig time)

    def flash_times(self, until: float) -> list[float]:
        """Rising edges of every flash from STROBE ON up to ``until`` (rig time)."""
        if self.strobe_on is None:
            return []
        out, k = [], 0
        end = until if self.strobe_off is None else min(until, self.strobe_off - self.width_s)
        while True:
            t = self.strobe_on + self.phase_s + k * self.period_s
            if t > end:
                return out
            out.append(t)
            k += 1


class VirtualHost:
    """Drives a :class:`SimFirmware` on simulated time and logs like the studio's rig client."""

    def __init__(self, log_path: str | Path, *, epoch: float = 1_700_000_000.0, mono0: float = 1000.0,
                 url: str = "sim://virtual-rig"):
        self.now = 0.0
        self.epoch, self.mono0 = epoch, mono0
        self.fw = SimFirmware(clock=lambda: self.now)
        self.log = RigLog(log_path, clock=lambda: (self.epoch + self.now, self.mono0 + self.now))
        self._next_id = 1
        self._read = 0
        self._last_tx = 0.0
        self.url = url
        self.last_events: list[P.Event] = []

    # -- wire --------------------------------------------------------------------------------
    def _drain(self) -> list[P.Reply | P.Event]:
        """Log every line the firmware has sent since the last drain (at their arrival times)."""
        out = []
        while self._read < len(self.fw.out):
            raw = self.fw.out[self._read]
            self._read += 1
            self.now += len(raw) * BYTE_S
            msg = P.parse_line(raw.rstrip(b"\n"))
            t_dev = msg.fields.get("t")
            if isinstance(msg, P.Event):
                self.log.write("rx", type="event", name=msg.name, line=msg.raw,
                               t_dev_us=int(t_dev) if t_dev else None, fields=msg.fields)
            else:
                self.log.write("rx", type="reply", id=msg.request_id, ok=msg.ok, line=msg.raw,
                               t_dev_us=int(t_dev) if t_dev and t_dev.isdigit() else None)
            out.append(msg)
        return out

    def call(self, command: P.Command, internal: bool = False) -> P.Reply:
        """Send one request, log it and everything that comes back; returns the reply."""
        rid = self._next_id
        self._next_id = self._next_id % 65535 + 1
        line = command.encode(rid)
        self.log.write("tx", id=rid, line=line.decode("ascii").rstrip("\n"), attempt=1, internal=internal)
        self._last_tx = self.now
        self.now += len(line) * BYTE_S
        self.fw.receive(line, now=self.now)
        self.now += FIRMWARE_S
        reply = None
        self.last_events = []
        for msg in self._drain():
            if isinstance(msg, P.Reply) and msg.request_id == rid:
                reply = msg
            elif isinstance(msg, P.Event):
                self.last_events.append(msg)
        if reply is None or not reply.ok:
            raise RuntimeError(f"virtual rig refused {line!r}: {reply.raw if reply else 'no reply'}")
        return reply

    def wait_until(self, t: float) -> None:
        """Let rig time pass to ``t``, sending the client's idle heartbeat (STATUS every 0.5 s)."""
        while self._last_tx + HEARTBEAT_S < t:
            self.now = max(self.now, self._last_tx + HEARTBEAT_S)
            self.call(P.status(), internal=True)
        self.now = max(self.now, t)
        self.fw.advance(self.now)
        self._drain()

    # -- the client's sequences ----------------------------------------------------------------
    def connect(self, watchdog_ms: int = 2000) -> P.Hello:
        self._drain()  # BOOT
        self.log.write("state", state="connecting", detail=self.url)
        hello = P.Hello.from_reply(self.call(P.hello(), internal=True))
        self.call(P.wdog(watchdog_ms), internal=True)
        self.call(P.safe_lights("none"), internal=True)
        self.call(P.status(), internal=True)
        self.call(P.trig_get(), internal=True)
        self.log.write("state", state="ready",
                       detail=f"{self.url} · firmware {hello.fw} (protocol {hello.proto}, {hello.board})")
        return hello

    def lights(self, on: bool = True) -> None:
        self.call(P.light("all", on))

    def configure_strobe(self, freq_hz: float, width_us: int, phase_us: int = 0) -> dict:
        return dict(self.call(P.strobe_cfg(freq_hz, width_us, phase_us, 0)).fields)

    def _trig_time(self, reply: P.Reply) -> float:
        return (int(reply.fields["t"]) - self.fw.us(0.0)) / 1e6

    def record(self, name: str, expression: str, duration: float, strobe: bool, tail: float = 0.45) -> TakeTiming:
        """One recording: (strobe on,) record all, ``duration`` s, record stop (, strobe off).

        The strobe keeps flashing ``tail`` s after REC STOP: camcorders stop recording a
        latency after their trigger (the operator waits before stopping the lights).
        """
        strobe_reply = None
        strobe_on = None
        if strobe:
            strobe_reply = self.call(P.strobe_start())
            strobe_on = (int(strobe_reply.fields["t"]) - self.fw.us(0.0)) / 1e6
        rec = self.call(P.rec_start("all"))
        trigger = self._trig_time(rec)
        start = self.now
        self.log.write("take", action="start", name=name, expression=expression,
                       strobe=dict(strobe_reply.fields) if strobe_reply else {}, record=dict(rec.fields))
        # a camera's record trigger is a pulse (100 ms by default): REC STOP must wait for its end
        pulse_end = max(self.fw.pulse_end.values(), default=self.now)
        self.wait_until(max(start + duration, pulse_end + 0.005))
        rec_stop = self.call(P.rec_stop("all"))
        if strobe:
            self.wait_until(self.now + tail)
        stop_reply = self.call(P.strobe_stop()) if strobe else None
        strobe_off = None
        for ev in self.last_events if stop_reply is not None else []:
            if ev.name == "STROBE OFF":
                strobe_off = (int(ev.fields["t"]) - self.fw.us(0.0)) / 1e6
        self.log.write("take", action="stop", name=name, expression=expression,
                       strobe=dict(stop_reply.fields) if stop_reply else {}, record=dict(rec_stop.fields))
        s = self.fw.strobe
        return TakeTiming(name, expression, start, self.now, trigger, self._trig_time(rec_stop), strobe_on,
                          s.period_ns / 1e9 if strobe else None, s.width_ns / 1e9 if strobe else None,
                          s.phase_ns / 1e9 if strobe else None, strobe_off)

    def note(self, message: str) -> None:
        self.log.write("note", message=message)

    def close(self) -> None:
        self.call(P.safe_now(), internal=True)
        self.log.write("state", state="closed", detail="")
        self.log.close()

    # -- clocks ------------------------------------------------------------------------------
    def host_time(self, rig_s: float) -> float:
        return self.epoch + rig_s

    def device_us(self, rig_s: float) -> int:
        return self.fw.us(rig_s)
