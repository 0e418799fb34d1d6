"""The one take sequence, for the rig panel, ``studio rig take`` and the virtual rig's rig script.

A take, as strobe synchronisation needs it (every recording starts and ends dark, so each
camera's first and last frames show when its exposure began and ended relative to the flashes):

    start:  STROBE CFG (the take's strobe settings)  →  REC START all  →  wait the lead-in
            (≥ every camera's start latency; default 0.4 s)  →  STROBE START   → take record "start"
    stop:   STROBE STOP  →  wait the tail (default 0.2 s)  →  REC STOP all    → take record "stop"

:class:`TakeRunner` runs it over a :class:`RigLink` — ``call(command) → Reply`` (blocking),
``sleep(seconds)`` and ``log(kind, **fields)`` — which the real client (:class:`ClientLink`, on
the caller's thread: never the GUI's) and the virtual rig's simulated host both provide, so the
three paths send the same commands in the same order and write one rig-log record format::

    {"kind": "take", "action": "start", "name", "expression", "lead_s",
     "strobe": {STROBE START reply fields: t (device µs), ...}, "strobe_config": {STROBE CFG reply fields},
     "record": {REC START reply fields: t, rec, fired}}
    {"kind": "take", "action": "stop", "name", "expression", "tail_s",
     "strobe": {STROBE STOP reply fields: t, pulses}, "record": {REC STOP reply fields}}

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

__all__ = ["TakeState", "TakePlan", "TakeRecord", "RigLink", "ClientLink", "TakeRunner", "TakeError",
           "LEAD_S", "TAIL_S"]

LEAD_S = 0.4   # s between REC START and STROBE START: ≥ every camcorder's start latency
TAIL_S = 0.2   # s between STROBE STOP and REC STOP: every camera sees the dark after the last flash


class TakeState(str, enum.Enum):
    IDLE = "idle"
    STARTING = "starting"
    RECORDING = "recording"
    STOPPING = "stopping"
    FAILED = "failed"


class TakeError(RuntimeError):
    """A take could not start or stop (what failed is in the message)."""


@dataclass(frozen=True)
class TakePlan:
    """What to record: the take's name and expression, the strobe settings (a ``STROBE CFG``
    command; None keeps the rig's current configuration), lead-in and tail (s)."""

    name: str
    expression: str = ""
    strobe: P.Command | None = None
    lead_s: float = LEAD_S
    tail_s: float = TAIL_S

    def __post_init__(self) -> None:
        if self.lead_s < 0 or self.tail_s < 0:
            raise ValueError(f"lead-in and tail must be ≥ 0 s, got {self.lead_s} and {self.tail_s}")


@dataclass
class TakeRecord:
    """A take boundary as logged (the ``take`` record's fields)."""

    name: str
    expression: str
    action: str
    strobe: dict = field(default_factory=dict)
    record: dict = field(default_factory=dict)
    extra: dict = field(default_factory=dict)

    def fields(self) -> dict[str, Any]:
        return {"action": self.action, "name": self.name, "expression": self.expression, **self.extra,
                "strobe": self.strobe, "record": self.record}


class RigLink(Protocol):
    def call(self, command: P.Command) -> P.Reply: ...

    def sleep(self, seconds: float) -> None: ...

    def log(self, kind: str, **fields: Any) -> dict: ...


class ClientLink:
    """A :class:`~studio.rig.client.RigClient` as a :class:`RigLink` (blocking: not for a GUI thread).

    ``sleep`` ends early when :meth:`interrupt` is called (a stop asked during the lead-in)."""

    def __init__(self, client):
        self.client = client
        self._wake = threading.Event()

    def call(self, command: P.Command) -> P.Reply:
        return self.client.call(command)

    def sleep(self, seconds: float) -> None:
        self._wake.wait(seconds)
        self._wake.clear()

    def interrupt(self) -> None:
        self._wake.set()

    def log(self, kind: str, **fields: Any) -> dict:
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
        self.started_at: float | None = None   # time.monotonic() of the take start record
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
        """Strobe configured, record all, lead-in, strobe on; logs and returns the start record."""
        with self._lock:
            if self.busy:
                raise TakeError(f"a take is {self.state.value} ({self.plan.name if self.plan else '?'}); "
                                "stop it before starting another")
            self.plan = plan
            self._set(TakeState.STARTING)
        try:
            cfg = self.link.call(plan.strobe) if plan.strobe is not None else None
            rec = self.link.call(P.rec_start("all"))
            self.link.sleep(plan.lead_s)
            strobe = self.link.call(P.strobe_start())
        except Exception as exc:
            self._fail(f"start of take {plan.name or '(unnamed)'}", exc)
            raise TakeError(f"take {plan.name or '(unnamed)'} did not start: {exc}") from exc
        extra = {"lead_s": plan.lead_s}
        if cfg is not None:
            extra["strobe_config"] = dict(cfg.fields)
        record = TakeRecord(plan.name, plan.expression, "start", dict(strobe.fields), dict(rec.fields), extra)
        self.link.log("take", **record.fields())
        self.started_at = time.monotonic()
        self._set(TakeState.RECORDING)
        self.take_started.emit(record)
        return record

    def stop(self, plan: TakePlan | None = None) -> TakeRecord:
        """Strobe off, tail, record stop; logs and returns the stop record. ``plan`` names a take
        started elsewhere (another ``studio rig take start`` process); default: this runner's."""
        plan = plan or self.plan or TakePlan("")
        with self._lock:
            if self.state in (TakeState.STARTING, TakeState.STOPPING):
                raise TakeError(f"a take is {self.state.value}; wait for it")
            self.plan = plan
            self._set(TakeState.STOPPING)
        try:
            strobe = self.link.call(P.strobe_stop())
            self.link.sleep(plan.tail_s)
            rec = self.link.call(P.rec_stop("all"))
        except Exception as exc:
            self._fail(f"stop of take {plan.name or '(unnamed)'}", exc)
            raise TakeError(f"take {plan.name or '(unnamed)'} did not stop cleanly: {exc}") from exc
        record = TakeRecord(plan.name, plan.expression, "stop", dict(strobe.fields), dict(rec.fields),
                            {"tail_s": plan.tail_s})
        self.link.log("take", **record.fields())
        self.started_at = None
        self._set(TakeState.IDLE)
        self.take_stopped.emit(record)
        return record

    def _fail(self, what: str, exc: Exception) -> None:
        """A step failed: say so in the log, try to leave the rig dark and not recording."""
        message = f"{what} failed: {type(exc).__name__}: {exc}"
        try:
            self.link.log("note", message=message)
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
