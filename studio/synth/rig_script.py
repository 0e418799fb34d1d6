"""The virtual shoot's rig log: the rig firmware model driven on a simulated clock.

A real shoot's rig log is written by :class:`studio.rig.client.RigClient` while it drives the
controller. Here the same firmware model the emulator uses (:class:`studio.rig.sim.SimFirmware`)
is driven with the same command sequence as the client (handshake, watchdog heartbeats every
0.5 s) and the studio's one take sequence, :class:`studio.rig.takes.TakeRunner` (record all, a
dark lead-in with sync marks, strobe on … strobe off, sync marks, a dark tail, record stop — the
host is the runner's :class:`~studio.rig.takes.RigLink`), on a simulated clock, and every request, reply, event, state change and take boundary is written by
:class:`studio.rig.riglog.RigLog` — so synthetic logs are byte-for-byte in the real format and
carry the device times (µs) the session's strobe timing comes from.

Clocks: *rig time* ``s`` is seconds since the virtual shoot began. The host wall clock is
``epoch + s`` and the host monotonic clock ``mono0 + s``; the device clock is µs since the
firmware booted (at rig time 0). Bytes take 10 bits at 115,200 baud on the wire.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from studio.rig import protocol as P
from studio.rig.takes import StrobeSettings, TakePlan, TakeRunner
from studio.rig.riglog import RigLog
from studio.rig.sim import SimFirmware

__all__ = ["VirtualHost", "TakeTiming"]

BYTE_S = 10.0 / 115200.0       # one byte on the wire (8N1)
HEARTBEAT_S = 0.5              # the client's idle STATUS period
FIRMWARE_S = 0.0002            # firmware time to parse and execute one line
#: dark lead-in from REC START to STROBE START (s): longer than any camcorder's start latency
#: (≤ 0.25 s in the virtual rig, :mod:`studio.synth.cameras`) plus a few frames
LEAD_S = 0.4
#: dark tail from STROBE STOP to REC STOP (s): a few frames in every camera after the last flash
TAIL_S = 0.1
#: sync marks: single flashes in the dark lead-in and tail, this many strobe periods apart
#: (and from the strobe's first and last flash). A flash that falls in a camera's vertical
#: blanking (its readout is ≈ 85 % of the frame) lights whole frames and says nothing of the
#: camera's sub-frame phase; flashes (n + ½) periods apart split half a frame apart, so of two
#: at least one splits inside the rows of every camera whose blanking is under half a frame.
#: (The take runner's defaults, :mod:`studio.rig.takes`.)
MARK_SPACING_PERIODS = 2.5
#: sync marks before the strobe and after it
MARKS = 2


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
    marks: list[float] = field(default_factory=list)  # rising edges of the sync marks (rig time)

    def flash_times(self, until: float) -> list[float]:
        """Rising edges of every flash of the strobe (not the sync marks) from STROBE ON up to
        ``until`` (rig time)."""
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
        """Send one request, log it and everything that comes back; returns the reply.

        A REC or TRIG command while a camera's trigger pulse still runs waits for the pulse's end
        first (the firmware would answer BUSY; the real client retries until it is over)."""
        if command.verb in ("REC", "TRIG") and not internal and self.fw.pulse_end:
            pulse_end = max(self.fw.pulse_end.values())
            if pulse_end + 0.005 > self.now:
                self.wait_until(pulse_end + 0.005)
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
        if command.text == "STROBE STOP":
            self._stop_events = list(self.last_events)
        return reply

    # -- the take runner's link (studio.rig.takes.RigLink): rig time, s -------------------------
    def sleep(self, seconds: float) -> None:
        self.wait_until(self.now + seconds)

    def sleep_until(self, t: float) -> None:
        self.wait_until(t)

    def clock(self) -> float:
        return self.now

    def reply_time(self, reply: P.Reply) -> float:
        """Rig time of a reply's device stamp (its ``t``), else of its arrival."""
        t = reply.fields.get("t")
        return (int(t) - self.fw.us(0.0)) / 1e6 if t is not None and str(t).isdigit() else self.now

    def log_record(self, kind: str, **fields) -> dict:
        return self.log.write(kind, **fields)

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
        self._strobe_cfg = (freq_hz, width_us, phase_us)
        return dict(self.call(P.strobe_cfg(freq_hz, width_us, phase_us, 0)).fields)

    def _trig_time(self, reply: P.Reply) -> float:
        return (int(reply.fields["t"]) - self.fw.us(0.0)) / 1e6

    def record(self, name: str, expression: str, duration: float, strobe: bool, lead: float = LEAD_S,
               tail: float = TAIL_S) -> TakeTiming:
        """One recording with the studio's take sequence (:class:`studio.rig.takes.TakeRunner`):
        record all, (``lead`` s dark with sync marks, strobe on, ``duration`` s, strobe off, sync
        marks, ``tail`` s dark,) record stop. The strobe is the one :meth:`configure_strobe` set.

        Under the strobe every recording starts and ends dark: the lead-in outlasts every
        camcorder's start latency, so the first flash and the last one fall inside every camera's
        recording and show as brightness edges (the first lights only the lower rows of one frame,
        the last only the upper rows of another). Those edges are what strobe synchronisation
        measures (Bradley et al. 2009 §4: the split scanline of a flash). With the strobe running
        all through a recording (as before) every row of every frame integrates exactly one
        flash, per-row brightness is flat and the cameras' sub-frame offsets are unobservable.
        """
        settings = StrobeSettings(*self._strobe_cfg) if strobe else None
        plan = TakePlan(name, expression, settings, configure=False, lead_s=lead,
                        tail_s=tail if strobe else 0.0, marks=MARKS, mark_spacing=MARK_SPACING_PERIODS)
        runner = TakeRunner(self)
        begun = runner.start(plan)
        self.wait_until(self.now + duration)
        ended = runner.stop()
        strobe_off = None
        for ev in getattr(self, "_stop_events", []) if strobe else []:
            if ev.name == "STROBE OFF":
                strobe_off = (int(ev.fields["t"]) - self.fw.us(0.0)) / 1e6
        s = self.fw.strobe
        return TakeTiming(name, expression, begun.times["at"], ended.times["at"], begun.times["trigger"],
                          ended.times["trigger"], begun.times.get("strobe_on"),
                          s.period_ns / 1e9 if strobe else None, s.width_ns / 1e9 if strobe else None,
                          s.phase_ns / 1e9 if strobe else None, strobe_off,
                          begun.times.get("marks", []) + ended.times.get("marks", []))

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
