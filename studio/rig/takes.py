"""The one take sequence, for the rig panel, ``studio rig take`` and the virtual rig's rig script.

A take, as strobe synchronisation needs it (every recording starts and ends dark, so each
camera's first and last lit frames show when its exposure began and ended relative to the flashes):

    start:  [STROBE CFG: the take's strobe]  →  REC START all  →  take record "start"  →  wait the
            lead-in (≥ every camera's start latency; default 0.4 s)  →  sync marks  →  STROBE START
    stop:   STROBE STOP  →  sync marks  →  wait the tail (default 0.2 s)  →  REC STOP all  →
            take record "stop"

Sync marks are single flashes (``STROBE CFG … count 1``, ``STROBE START``) in the dark lead-in and
tail, ``mark_spacing`` strobe periods apart (and from the strobe's first and last flash): a flash
that falls in a camera's vertical blanking lights whole frames and says nothing of its sub-frame
phase; two flashes (n + ½) periods apart split half a frame apart, so one of them splits inside the
rows of every camera (Bradley et al. 2009 §4, the split scanline of a flash).

:class:`TakeRunner` runs it over a :class:`RigLink` — ``call(command) → Reply`` (blocking),
``sleep(s)``, ``sleep_until(t)``, ``clock()`` and ``reply_time(reply)`` on one clock (s), and
``log_record(kind, **fields)`` — which the real client (:class:`ClientLink`, on the caller's
thread: never the GUI's) and the virtual rig's simulated host both provide, so the three paths send
the same commands in the same order and write one rig-log record format::

    {"kind": "take", "action": "start", "name", "expression", "lead_s", "tail_s", "marks",
     "strobe": {"freq_hz", "width_us", "phase_us"} (the take's strobe; {} for steady light),
     "record": {REC START reply fields: t (device µs), rec, fired}}
    {"kind": "take", "action": "stop", "name", "expression",
     "strobe": {STROBE STOP reply fields: pulses, ...}, "record": {REC STOP reply fields}}

The take spans the recording (dark ends included): the start record follows REC START, the stop
record REC STOP; the flashes' device times are the log's ``STROBE ON`` / ``STROBE OFF`` events.

States (``state_changed`` signal, psygnal, emitted on the thread running the sequence):
``idle → starting → recording → stopping → idle``; a failed step goes to ``failed`` (the runner
then tries to leave the rig dark and not recording) and the next start is allowed again.
"""

from __future__ import annotations

import enum
import threading
import time
from dataclasses import dataclass, field
from typing import Any, Protocol

from psygnal import Signal

from studio.rig import protocol as P

__all__ = ["TakeState", "StrobeSettings", "TakePlan", "TakeRecord", "RigLink", "ClientLink", "TakeRunner",
           "TakeError", "LEAD_S", "TAIL_S", "MARKS", "MARK_SPACING"]

LEAD_S = 0.4        # s from REC START to the first flash: ≥ every camcorder's start latency
TAIL_S = 0.2        # s from the last flash to REC STOP: every camera sees the dark after it
MARKS = 2           # sync marks before the strobe and after it
MARK_SPACING = 2.5  # strobe periods between marks (and from the strobe's first and last flash)


class TakeState(str, enum.Enum):
    IDLE = "idle"
    STARTING = "starting"
    RECORDING = "recording"
    STOPPING = "stopping"
    FAILED = "failed"


class TakeError(RuntimeError):
    """A take could not start or stop (what failed is in the message)."""


@dataclass(frozen=True)
class StrobeSettings:
    """The strobe of a take: frequency (Hz), pulse width (µs), phase of the first pulse (µs)."""

    freq_hz: float
    width_us: int
    phase_us: int = 0

    @property
    def period_s(self) -> float:
        return 1.0 / self.freq_hz

    def command(self, count: int = 0) -> P.Command:
        return P.strobe_cfg(self.freq_hz, self.width_us, self.phase_us, count)

    def to_dict(self) -> dict:
        return {"freq_hz": self.freq_hz, "width_us": self.width_us, "phase_us": self.phase_us}


@dataclass(frozen=True)
class TakePlan:
    """What to record: name, expression, the strobe (None: steady light, no strobe commands),
    whether to configure it first (``configure``; the virtual rig configures once per shoot),
    lead-in and tail (s), sync marks before and after the strobe and their spacing (periods)."""

    name: str
    expression: str = ""
    strobe: StrobeSettings | None = None
    configure: bool = True
    lead_s: float = LEAD_S
    tail_s: float = TAIL_S
    marks: int = MARKS
    mark_spacing: float = MARK_SPACING

    def __post_init__(self) -> None:
        if self.lead_s < 0 or self.tail_s < 0:
            raise ValueError(f"lead-in and tail must be ≥ 0 s, got {self.lead_s} and {self.tail_s}")
        if self.marks < 0 or self.mark_spacing <= 0:
            raise ValueError(f"sync marks: {self.marks} marks, {self.mark_spacing} periods apart is not a plan")


@dataclass
class TakeRecord:
    """A take boundary: the logged ``take`` record's fields, and (``times``, not logged) when its
    steps happened on the link's clock: ``at`` (the record), ``trigger`` (the REC reply),
    ``strobe_on`` and ``marks`` (flash rising edges)."""

    name: str
    expression: str
    action: str
    strobe: dict = field(default_factory=dict)
    record: dict = field(default_factory=dict)
    extra: dict = field(default_factory=dict)
    times: dict = field(default_factory=dict)

    def fields(self) -> dict[str, Any]:
        return {"action": self.action, "name": self.name, "expression": self.expression, **self.extra,
                "strobe": self.strobe, "record": self.record}


class RigLink(Protocol):
    def call(self, command: P.Command) -> P.Reply: ...

    def sleep(self, seconds: float) -> None: ...

    def sleep_until(self, t: float) -> None: ...

    def clock(self) -> float: ...

    def reply_time(self, reply: P.Reply) -> float: ...

    def log_record(self, kind: str, **fields: Any) -> dict: ...


class ClientLink:
    """A :class:`~studio.rig.client.RigClient` as a :class:`RigLink` (blocking: not for a GUI thread).

    Its clock is the host's monotonic clock. A reply's time is its device stamp (``t``, µs) on that
    clock: device time plus the smallest (arrival − stamp) seen so far — the minimum-delay estimate
    of the clock offset (Cristian 1989), within the link's latency jitter (≈ 1 ms on USB serial),
    so sync marks are spaced by the device's clock, not by when replies happened to arrive.
    ``sleep`` ends early on :meth:`interrupt` (a stop asked during the lead-in)."""

    def __init__(self, client):
        self.client = client
        self._wake = threading.Event()
        self._offset: float | None = None   # host monotonic − device seconds, minimum seen

    def call(self, command: P.Command) -> P.Reply:
        return self.client.call(command)

    def clock(self) -> float:
        return time.monotonic()

    def reply_time(self, reply: P.Reply) -> float:
        now = time.monotonic()
        t = str(reply.fields.get("t", ""))
        if not t.isdigit():
            return now
        device = int(t) / 1e6
        offset = now - device
        self._offset = offset if self._offset is None else min(self._offset, offset)
        return device + self._offset

    def sleep(self, seconds: float) -> None:
        if seconds > 0 and self._wake.wait(seconds):
            self._wake.clear()   # an interrupt cuts one wait short (the lead-in), not the next ones

    def sleep_until(self, t: float) -> None:
        self.sleep(t - time.monotonic())

    def interrupt(self) -> None:
        self._wake.set()

    def log_record(self, kind: str, **fields: Any) -> dict:
        return self.client.log_record(kind, **fields)


class TakeRunner:
    """Runs the take sequence over a :class:`RigLink` (see the module docstring)."""

    state_changed = Signal(str)
    take_started = Signal(object)     # TakeRecord
    take_stopped = Signal(object)     # TakeRecord
    take_failed = Signal(str)         # why

    def __init__(self, link: RigLink):
        self.link = link
        self.state = TakeState.IDLE
        self.plan: TakePlan | None = None
        self.started_at: float | None = None   # time.monotonic() when the strobe started
        self._start_record: TakeRecord | None = None
        self._phase_s = 0.0
        self._lock = threading.Lock()

    # -- state ---------------------------------------------------------------------------------
    def _set(self, state: TakeState) -> None:
        self.state = state
        self.state_changed.emit(state.value)

    @property
    def busy(self) -> bool:
        """A sequence is running or a take is recording: no new take may start."""
        return self.state in (TakeState.STARTING, TakeState.RECORDING, TakeState.STOPPING)

    # -- the sequence (blocking) ------------------------------------------------------------------
    def start(self, plan: TakePlan) -> TakeRecord:
        """Record all, lead-in, sync marks, strobe on; returns the start record (see the module
        docstring). Blocks for the lead-in: run it off a GUI thread (:meth:`start_async`)."""
        with self._lock:
            if self.busy:
                raise TakeError(f"a take is {self.state.value} ({self.plan.name if self.plan else '?'}); "
                                "stop it before starting another")
            self.plan = plan
            self._set(TakeState.STARTING)
        link, s = self.link, plan.strobe
        try:
            self._phase_s = s.phase_us * 1e-6 if s is not None else 0.0
            if s is not None and plan.configure:
                self._note_phase(link.call(s.command()))
            rec = link.call(P.rec_start("all"))
            record = TakeRecord(plan.name, plan.expression, "start", s.to_dict() if s else {}, dict(rec.fields),
                                {"lead_s": plan.lead_s, "tail_s": plan.tail_s, "marks": plan.marks if s else 0},
                                {"trigger": link.reply_time(rec), "at": link.clock()})
            link.log_record("take", **record.fields())
            if s is not None:
                link.sleep(plan.lead_s)
                marks = self._marks(plan)
                if marks:
                    link.sleep_until(marks[-1] + plan.mark_spacing * s.period_s)
                on = link.call(P.strobe_start())
                record.times.update(strobe_on=link.reply_time(on), marks=marks)
        except Exception as exc:
            self._fail(f"start of take {plan.name or '(unnamed)'}", exc)
            raise TakeError(f"take {plan.name or '(unnamed)'} did not start: {exc}") from exc
        self.started_at = time.monotonic()
        self._start_record = record
        self._set(TakeState.RECORDING)
        self.take_started.emit(record)
        return record

    def stop(self, plan: TakePlan | None = None) -> TakeRecord:
        """Strobe off, sync marks, tail, record stop; returns the stop record. ``plan`` names a take
        started elsewhere (another ``studio rig take start`` process); default: this runner's."""
        plan = plan or self.plan or TakePlan("")
        with self._lock:
            if self.state in (TakeState.STARTING, TakeState.STOPPING):
                raise TakeError(f"a take is {self.state.value}; wait for it")
            self.plan = plan
            self._set(TakeState.STOPPING)
        link, s = self.link, plan.strobe
        started = getattr(self, "_start_record", None)
        try:
            off_fields: dict = {}
            marks: list[float] = []
            if s is not None:
                off = link.call(P.strobe_stop())
                off_fields = dict(off.fields)
                strobe_on = started.times.get("strobe_on") if started is not None else None
                if plan.marks:
                    if strobe_on is not None:   # the last flash rose (pulses − 1) periods after the first
                        last = strobe_on + self._phase_s + (int(off.fields.get("pulses", 1)) - 1) * s.period_s
                    else:                       # started by another process: within a period of now
                        last = link.reply_time(off)
                    link.sleep_until(last + plan.mark_spacing * s.period_s)
                    marks = self._marks(plan)
                link.sleep(plan.tail_s)
            rec = link.call(P.rec_stop("all"))
        except Exception as exc:
            self._fail(f"stop of take {plan.name or '(unnamed)'}", exc)
            raise TakeError(f"take {plan.name or '(unnamed)'} did not stop cleanly: {exc}") from exc
        record = TakeRecord(plan.name, plan.expression, "stop", off_fields, dict(rec.fields), {},
                            {"trigger": link.reply_time(rec), "marks": marks})
        link.log_record("take", **record.fields())
        record.times["at"] = link.clock()
        self.started_at = None
        self._start_record = None
        self._set(TakeState.IDLE)
        self.take_stopped.emit(record)
        return record

    def _marks(self, plan: TakePlan) -> list[float]:
        """``plan.marks`` single flashes ``mark_spacing`` periods apart; their times (link clock).
        The strobe is left configured as the take's."""
        s = plan.strobe
        if not plan.marks or s is None:
            return []
        link = self.link
        cfg = link.call(P.strobe_cfg(s.freq_hz, s.width_us, 0, 1))
        # each pulse rises the timer's realised phase after STROBE START (0 µs asked is 8 µs on
        # the board), as STROBE ON's phase_ns says in the log: the mark is then, not at the reply
        phase = str(cfg.fields.get("phase_ns", "0"))
        phase_s = int(phase) / 1e9 if phase.isdigit() else 0.0
        times: list[float] = []
        for i in range(plan.marks):
            if i:
                link.sleep_until(times[-1] + plan.mark_spacing * s.period_s)
            reply = link.call(P.strobe_start())
            times.append(link.reply_time(reply) + phase_s)
            link.sleep(2 * s.width_us * 1e-6)   # the pulse is over: the strobe is idle again
        self._note_phase(link.call(s.command()))
        return times

    def _note_phase(self, reply: P.Reply) -> None:
        """The strobe's realised phase (the timer rounds it: 0 µs asked is 8 µs on the board)."""
        phase = str(reply.fields.get("phase_ns", ""))
        if phase.isdigit():
            self._phase_s = int(phase) / 1e9

    def _fail(self, what: str, exc: Exception) -> None:
        """A step failed: say so in the log, try to leave the rig dark and not recording."""
        message = f"{what} failed: {type(exc).__name__}: {exc}"
        try:
            self.link.log_record("note", message=message)
        except Exception:
            pass
        for cleanup in (P.strobe_stop(), P.rec_stop("all")):
            try:
                self.link.call(cleanup)
            except Exception:
                pass   # the firmware watchdog covers a link that is gone
        self.started_at = None
        self._set(TakeState.FAILED)
        self.take_failed.emit(message)

    # -- off the caller's thread (the GUI) ------------------------------------------------------
    def start_async(self, plan: TakePlan) -> threading.Thread:
        """:meth:`start` on a thread of its own; results arrive as signals (on that thread)."""
        if self.busy:
            raise TakeError(f"a take is {self.state.value}; stop it before starting another")
        return self._spawn(self.start, plan)

    def stop_async(self, plan: TakePlan | None = None) -> threading.Thread:
        interrupt = getattr(self.link, "interrupt", None)
        if self.state is TakeState.STARTING and interrupt is not None:
            interrupt()   # a stop during the lead-in: the start finishes at once, then stops
        return self._spawn(self._stop_after_start, plan)

    def _stop_after_start(self, plan) -> None:
        deadline = time.monotonic() + 10.0
        while self.state is TakeState.STARTING and time.monotonic() < deadline:
            time.sleep(0.01)
        if self.state is TakeState.RECORDING or plan is not None:
            self.stop(plan)

    def _spawn(self, fn, *args) -> threading.Thread:
        def run():
            try:
                fn(*args)
            except TakeError:
                pass   # reported through take_failed
            except Exception as exc:  # noqa: BLE001 — never die silently on the take thread
                self.take_failed.emit(f"{type(exc).__name__}: {exc}")

        t = threading.Thread(target=run, name="take-runner", daemon=True)
        t.start()
        return t
