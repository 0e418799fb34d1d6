"""The rig client: one thread owns the serial port; commands go through a queue.

:class:`RigClient` opens its port with ``serial.serial_for_url`` (a real board such as
``/dev/ttyACM0``, the emulated firmware's pty, ``socket://``, or ``sim://``) and runs a state
machine on its own thread::

    absent ──► connecting ──► ready ◄──► busy
      ▲  (no port)   │  (handshake)  │       │
      └──────────────┴───── fault ◄──┴───────┘   (timeouts, unplug, reboot; reconnect w/ backoff)

Guarantees:

- **Nothing is lost silently.** :meth:`RigClient.submit` returns a Future that gets the reply,
  or fails with :class:`RigCommandError` (the firmware said ``ERR``), :class:`RigTimeout` (no reply
  after every resend; the outcome is unknown and the state is re-read on reconnect) or
  :class:`RigDisconnected` (not connected: the command was not sent, or the link died with it in
  flight). Commands are never queued for a later connection: a stale "record" is never replayed.
- **Nothing is done twice.** One request is in flight at a time; a resend reuses the same id and
  bytes, and the firmware answers a repeated (id, content) from its reply cache without executing
  it again.
- **State is read, not assumed.** Each (re)connection does HELLO (protocol, firmware, pin map),
  arms the firmware's host watchdog, and reads STATUS and the trigger shapes; an idle client sends
  STATUS every ``heartbeat_s`` (the heartbeat that keeps the watchdog fed).
- **Safe state** on :meth:`close` (``SAFE NOW``: strobe stopped, safe lights, triggers released)
  and, through the firmware's watchdog, whenever the host goes silent (crash, unplug, hang).

Threads: every signal (``state_changed``, ``event_received``, ``status_changed``,
``line_logged``) and every Future callback fires **on the client's thread**. GUI code must hop
to its own thread (``studio.gui.rig.panel`` does so with queued Qt signals). The public methods
are thread-safe; :meth:`call` blocks and must not be used on a GUI thread.
"""

from __future__ import annotations

import atexit
import dataclasses
import enum
import queue
import random
import threading
import time
import weakref
from concurrent.futures import Future
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import serial
from psygnal import Signal

from studio.rig import protocol as P
from studio.rig.riglog import RigLog

__all__ = ["RigState", "RigError", "RigTimeout", "RigDisconnected", "RigCommandError",
           "RigClient"]


class RigState(str, enum.Enum):
    ABSENT = "absent"  # no device at the URL (never connected yet), retrying
    CONNECTING = "connecting"  # port open, handshake running
    READY = "ready"  # idle, commands accepted
    BUSY = "busy"  # a command in flight
    FAULT = "fault"  # link lost / no reply / bad handshake; reconnecting with backoff
    CLOSED = "closed"  # close() was called


class RigError(Exception):
    """Base class of the client's errors."""


class RigTimeout(RigError):
    """No reply after every resend. Whether the command ran is unknown (state is re-read)."""


class RigDisconnected(RigError):
    """The rig is not connected (command not sent), or the link died with the command in flight."""


class RigCommandError(RigError):
    """The firmware answered ``ERR <code> <message>``."""

    def __init__(self, command: str, code: str, message: str):
        super().__init__(f"{command}: {code} {message}")
        self.command, self.code, self.message = command, code, message


class _LinkLost(Exception):
    pass


@dataclass
class _Pending:
    command: P.Command
    future: Future
    internal: bool
    request_id: int = 0
    line: bytes = b""
    attempts: int = 0
    sent_at: float = 0.0
    busy_deadline: float = 0.0  # REC/TRIG answered BUSY are retried (new id) until then


_live_clients: "weakref.WeakSet[RigClient]" = weakref.WeakSet()


@atexit.register
def _close_all_at_exit() -> None:  # safe state on interpreter exit
    for client in list(_live_clients):
        try:
            client.close(timeout=2.0)
        except Exception:
            pass


class RigClient:
    """A connection to the rig at ``url`` (see the module docstring for the guarantees).

    Parameters (times in seconds unless the name says ms):
        reply_timeout: wait for a reply before resending (s); ``attempts`` sends in all.
        heartbeat_s: idle interval between STATUS heartbeats.
        watchdog_ms: armed on the firmware at each connection (``None``: leave it as it is,
            e.g. for one-shot CLI calls; 0 disables it).
        safe_lights: panels lit in the firmware's safe state (``None``: leave it).
        safe_on_close: send ``SAFE NOW`` when closing.
        backoff: (first, max) wait between reconnection attempts, doubling after each failure.
        handshake_timeout: how long HELLO is retried after opening (a real Uno reboots on open
            and needs ≈1.5 s).
        log: a :class:`RigLog`, or a session folder/file path for one, or ``None``.
        expected_pins: ``{"strobe": "D9", "panels": [...], "cameras": [...]}`` from the rig
            configuration; a different firmware pin map is reported in :attr:`warnings`.
    """

    state_changed = Signal(str, str)  # (state, human detail)
    event_received = Signal(object)  # protocol.Event
    status_changed = Signal(object)  # protocol.RigStatus
    line_logged = Signal(object)  # the rig-log record (dict)

    def __init__(self, url: str, *, reply_timeout: float = 0.25, attempts: int = 3,
                 heartbeat_s: float = 0.5, watchdog_ms: int | None = 2000,
                 safe_lights: P.Selection = None, safe_on_close: bool = True,
                 backoff: tuple[float, float] = (0.25, 4.0), handshake_timeout: float = 3.0,
                 log: RigLog | str | Path | None = None, expected_pins: dict | None = None,
                 baudrate: int = P.BAUDRATE):
        import studio.rig  # noqa: F401  (registers sim://)

        self.url = url
        self.reply_timeout = reply_timeout
        self.attempts = max(1, attempts)
        self.heartbeat_s = heartbeat_s
        self.watchdog_ms = watchdog_ms
        self.safe_lights = safe_lights
        self.safe_on_close = safe_on_close
        self.backoff = backoff
        self.handshake_timeout = handshake_timeout
        self.expected_pins = expected_pins
        self.baudrate = baudrate
        self._own_log = not isinstance(log, RigLog) and log is not None
        self.log: RigLog | None = RigLog(log) if self._own_log else log  # type: ignore[arg-type]

        self.state = RigState.ABSENT
        self.detail = ""
        self.hello: P.Hello | None = None
        self.status: P.RigStatus | None = None
        self.trigger_widths_ms: list[int] = []
        self.trigger_active_low = 0
        self.warnings: list[str] = []
        self.stats = {"sent": 0, "resent": 0, "replies": 0, "events": 0, "bad_lines": 0,
                      "timeouts": 0, "faults": 0, "connects": 0, "stale_replies": 0}
        self.last_round_trip_s: float | None = None
        #: REC/TRIG commands refused with BUSY (a camera's previous trigger pulse is still
        #: running) are retried, with a new id since they did not run, for up to this long (s).
        self.busy_wait_s = 2.5
        self._deferred: tuple[float, _Pending] | None = None

        self._queue: "queue.Queue[_Pending]" = queue.Queue()
        self._out: _Pending | None = None
        self._port: serial.SerialBase | None = None
        self._rx = bytearray()
        self._next_id = random.randint(1, 60000)
        self._stop = threading.Event()
        self._wake = threading.Event()
        self._ever_connected = False
        self._handshaking = False
        #: connection attempts finished (opened and handshaken, or failed): lets a one-shot
        #: caller stop waiting once the first attempt failed
        self.attempts_made = 0
        self._last_tx = 0.0
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None

    # -- lifecycle -------------------------------------------------------------------------
    def start(self) -> "RigClient":
        """Start the port thread (connects in the background); returns self."""
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name=f"rig-client {self.url}",
                                            daemon=True)
            _live_clients.add(self)
            self._thread.start()
        return self

    def wait_ready(self, timeout: float = 5.0, first_attempt_only: bool = False) -> bool:
        """Block until the state is ready/busy (not for GUI threads); False on timeout, or,
        with ``first_attempt_only``, as soon as the first connection attempt failed."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.state in (RigState.READY, RigState.BUSY):
                return True
            if first_attempt_only and self.attempts_made and \
                    self.state in (RigState.ABSENT, RigState.FAULT):
                return False
            time.sleep(0.005)
        return self.state in (RigState.READY, RigState.BUSY)

    def close(self, timeout: float = 3.0) -> None:
        """Safe state (if ``safe_on_close``), close the port, stop the thread. Idempotent.

        Waits up to ``timeout`` s for that; ``timeout=0`` returns at once (a GUI does so) and the
        thread finishes on its own — an interpreter exit still waits for it (atexit)."""
        self._stop.set()
        self._poke()
        if timeout and self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout)
        if self._thread is None or not self._thread.is_alive():
            _live_clients.discard(self)

    def __enter__(self) -> "RigClient":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()

    # -- commands --------------------------------------------------------------------------
    def submit(self, command: P.Command) -> Future:
        """Queue ``command``; the Future gets its :class:`~studio.rig.protocol.Reply` or an error.

        Never blocks. Fails at once with :class:`RigDisconnected` when not ready/busy.
        """
        fut: Future = Future()
        with self._lock:
            if self._stop.is_set() or self.state not in (RigState.READY, RigState.BUSY):
                fut.set_exception(RigDisconnected(
                    f"rig is {self.state.value}{': ' + self.detail if self.detail else ''}; "
                    f"{command.text!r} was not sent"))
                return fut
            self._queue.put(_Pending(command, fut, internal=False,
                                     busy_deadline=time.monotonic() + self.busy_wait_s))
        self._poke()
        return fut

    def call(self, command: P.Command, timeout: float | None = None) -> P.Reply:
        """Submit and wait for the reply (raises the command's error). Not for GUI threads."""
        fut = self.submit(command)
        limit = timeout if timeout is not None else self.reply_timeout * self.attempts + 2.0
        try:
            return fut.result(limit)
        except TimeoutError:
            raise RigTimeout(f"{command.text!r}: no answer within {limit:.1f} s") from None

    def ping(self) -> float:
        """Round trip of a PING, seconds."""
        t = time.perf_counter()
        self.call(P.ping())
        return time.perf_counter() - t

    def read_status(self) -> P.RigStatus:
        return P.RigStatus.from_reply(self.call(P.status()))

    def log_record(self, kind: str, **fields: Any) -> dict:
        """Write a record to the rig log (and ``line_logged``), e.g. a take boundary of
        :class:`studio.rig.takes.TakeRunner`; returns it."""
        return self._log(kind, **fields)

    # -- internals: thread ------------------------------------------------------------------
    def _poke(self) -> None:
        self._wake.set()
        port = self._port
        if port is not None:
            cancel = getattr(port, "cancel_read", None)
            if cancel is not None:
                try:
                    cancel()
                except Exception:
                    pass

    def _set_state(self, state: RigState, detail: str = "") -> None:
        with self._lock:
            old = self.state
            changed = state != self.state or detail != self.detail
            self.state, self.detail = state, detail
        if changed:
            if not {old, state} <= {RigState.READY, RigState.BUSY}:  # not every command
                self._log("state", state=state.value, detail=detail)
            self._emit(self.state_changed, state.value, detail)

    def _emit(self, signal, *args: Any) -> None:
        """Emit to subscribers; a failing subscriber (e.g. a deleted widget) never stops the
        port thread."""
        try:
            signal.emit(*args)
        except Exception as exc:
            if self.log is not None:
                self.log.write("note", message=f"a subscriber failed: {type(exc).__name__}: {exc}")

    def _log(self, kind: str, **fields: Any) -> dict:
        record = {"t": time.time(), "kind": kind, **fields}
        if self.log is not None:
            record = self.log.write(kind, **fields)
        self._emit(self.line_logged, record)
        return record

    def _run(self) -> None:
        delay = self.backoff[0]
        while not self._stop.is_set():
            self._set_state(RigState.CONNECTING, self.url)
            try:
                self._port = serial.serial_for_url(self.url, baudrate=self.baudrate, timeout=0.05,
                                                   write_timeout=1.0)
            except (serial.SerialException, OSError, ValueError) as exc:
                self._port = None
                state = RigState.FAULT if self._ever_connected else RigState.ABSENT
                self._set_state(state, f"cannot open {self.url}: {exc}; retrying in {delay:.1f} s")
                self.attempts_made += 1
                self._fail_queue("the rig is not connected")
                self._sleep(delay)
                delay = min(delay * 2, self.backoff[1])
                continue
            try:
                self._handshake()
                self._ever_connected = True
                self.stats["connects"] += 1
                delay = self.backoff[0]
                self._set_state(RigState.READY, self._describe())
                self.attempts_made += 1
                self._serve()
            except Exception as exc:  # timeouts, unplug, reboot, bad handshake: reconnect
                # (anything unexpected is a fault too: the port thread must never die)
                if not isinstance(exc, (_LinkLost, RigError, serial.SerialException, OSError,
                                        P.ProtocolError)):
                    self._log("note", message=f"unexpected {type(exc).__name__}: {exc}")
                self.stats["faults"] += 1
                self._fail_inflight(f"link lost ({exc}); the command may or may not have run — "
                                    "the rig state is re-read on reconnect")
                self._fail_queue(f"link lost ({exc})")
                self._close_port()
                if self._stop.is_set():
                    break
                self._set_state(RigState.FAULT, f"{exc}; reconnecting in {delay:.1f} s")
                self.attempts_made += 1
                self._sleep(delay)
                delay = min(delay * 2, self.backoff[1])
                continue
            break  # _serve returned: stop requested
        self._shutdown()

    def _sleep(self, seconds: float) -> None:
        self._wake.clear()
        deadline = time.monotonic() + seconds
        while not self._stop.is_set() and time.monotonic() < deadline:
            self._wake.wait(min(0.05, max(0.0, deadline - time.monotonic())))
            self._wake.clear()

    def _shutdown(self) -> None:
        self._fail_inflight("client closed")
        self._fail_queue("client closed")
        if self._port is not None and self.safe_on_close:
            try:
                self._transact(P.safe_now(), timeout=0.3, attempts=2)
            except Exception as exc:  # the firmware watchdog still covers us
                self._log("note", message=f"safe state on close failed: {exc}")
        self._close_port()
        self._set_state(RigState.CLOSED, "")
        if self._own_log and self.log is not None:
            self.log.close()
        _live_clients.discard(self)

    def _close_port(self) -> None:
        port, self._port = self._port, None
        self._rx.clear()
        if port is not None:
            try:
                port.close()
            except Exception:
                pass

    def _fail_queue(self, why: str) -> None:
        while True:
            try:
                pending = self._queue.get_nowait()
            except queue.Empty:
                return
            pending.future.set_exception(RigDisconnected(f"{pending.command.text!r} not sent: {why}"))

    def _fail_inflight(self, why: str) -> None:
        if self._deferred is not None:
            deferred, self._deferred = self._deferred[1], None
            deferred.future.set_exception(RigDisconnected(
                f"{deferred.command.text!r} not sent: {why.split(';')[0]}"))
        pending, self._out = self._out, None
        if pending is not None and not pending.future.done():
            pending.future.set_exception(RigDisconnected(f"{pending.command.text!r}: {why}"))

    def _describe(self) -> str:
        h = self.hello
        return f"{self.url} · firmware {h.fw} (protocol {h.proto}, {h.board})" if h else self.url

    # -- handshake --------------------------------------------------------------------------
    def _handshake(self) -> None:
        self._handshaking = True
        try:
            self._handshake_steps()
        finally:
            self._handshaking = False

    def _handshake_steps(self) -> None:
        port = self._port
        assert port is not None
        try:
            port.reset_input_buffer()
        except Exception:
            pass
        self._rx.clear()
        deadline = time.monotonic() + self.handshake_timeout
        reply = None
        while reply is None:
            try:
                reply = self._transact(P.hello(), timeout=self.reply_timeout * 2, attempts=1)
            except RigTimeout:
                if time.monotonic() > deadline or self._stop.is_set():
                    raise _LinkLost(f"no answer to HELLO within {self.handshake_timeout:.1f} s "
                                    "(is this the rig firmware?)") from None
        self.hello = hello = P.Hello.from_reply(reply)
        if hello.proto != P.PROTOCOL_VERSION:
            raise _LinkLost(f"firmware speaks protocol {hello.proto}, this studio speaks "
                            f"{P.PROTOCOL_VERSION}: update the firmware or the studio")
        self.warnings = self._check_pins(hello)
        for w in self.warnings:
            self._log("note", message=w)
        if self.watchdog_ms is not None:
            self._transact(P.wdog(self.watchdog_ms))
        if self.safe_lights is not None:
            self._transact(P.safe_lights(self.safe_lights))
        self._set_status(P.RigStatus.from_reply(self._transact(P.status())))
        shapes = self._transact(P.trig_get())
        self.trigger_widths_ms = [int(x) for x in shapes.fields["width_ms"].split(",")]
        self.trigger_active_low = P.parse_int(shapes.fields["low"])

    def _check_pins(self, hello: P.Hello) -> list[str]:
        exp = self.expected_pins
        if not exp:
            return []
        out = []
        if exp.get("strobe") and exp["strobe"] != hello.strobe_pin:
            out.append(f"rig config puts the strobe on {exp['strobe']}, firmware on {hello.strobe_pin}")
        for key, got, what in (("panels", hello.panel_pins, "panel"),
                               ("cameras", hello.camera_pins, "camera")):
            for i, (want, have) in enumerate(zip(exp.get(key, []), got), 1):
                if want and want != have:
                    out.append(f"rig config puts {what} {i} on {want}, firmware on {have}")
        return out

    # -- the loop ---------------------------------------------------------------------------
    def _transact(self, command: P.Command, timeout: float | None = None,
                  attempts: int | None = None) -> P.Reply:
        """Send an internal command from the port thread and pump until it is answered."""
        fut: Future = Future()
        pending = _Pending(command, fut, internal=True)
        if self._out is not None:
            raise RuntimeError("internal command while another is in flight")
        self._send(pending, attempts_limit=attempts)
        limit = attempts or self.attempts
        per = timeout or self.reply_timeout
        while not fut.done():
            self._pump_rx()
            if self._out is pending and time.monotonic() - pending.sent_at > per:
                if pending.attempts < limit:
                    self._resend(pending)
                else:
                    self._out = None
                    fut.set_exception(RigTimeout(f"no reply to {command.text!r}"))
        return fut.result()

    def _serve(self) -> None:
        while not self._stop.is_set():
            self._wake.clear()
            if self._out is None:
                pending = None
                if self._deferred is not None:  # keeps its place: the queue waits behind it
                    if time.monotonic() >= self._deferred[0]:
                        pending, self._deferred = self._deferred[1], None
                else:
                    try:
                        pending = self._queue.get_nowait()
                    except queue.Empty:
                        pass
                if pending is not None:
                    self._set_state(RigState.BUSY, self._describe())
                    self._send(pending)
                elif self._deferred is None and time.monotonic() - self._last_tx > self.heartbeat_s:
                    self._send(_Pending(P.status(), Future(), internal=True))
            self._pump_rx()
            out = self._out
            if out is not None and time.monotonic() - out.sent_at > self.reply_timeout:
                if out.attempts < self.attempts:
                    self._resend(out)
                else:
                    self._out = None
                    self.stats["timeouts"] += 1
                    waited = self.reply_timeout * out.attempts
                    out.future.set_exception(RigTimeout(
                        f"no reply to {out.command.text!r} after {out.attempts} sends over "
                        f"{waited:.2f} s; the outcome is unknown — reconnecting to re-read the "
                        "rig state"))
                    raise _LinkLost(f"no reply to {out.command.text!r}")
            if self.state is RigState.BUSY and self._queue.empty() and \
                    (self._out is None or self._out.internal):
                self._set_state(RigState.READY, self._describe())

    def _send(self, pending: _Pending, attempts_limit: int | None = None) -> None:
        pending.request_id = self._next_id
        self._next_id = self._next_id % 65535 + 1
        pending.line = pending.command.encode(pending.request_id)
        self._out = pending
        self._write(pending)

    def _resend(self, pending: _Pending) -> None:
        self.stats["resent"] += 1
        self._write(pending)

    def _write(self, pending: _Pending) -> None:
        assert self._port is not None
        pending.attempts += 1
        pending.sent_at = time.monotonic()
        self._last_tx = pending.sent_at
        self._port.write(pending.line)
        self.stats["sent"] += 1
        self._log("tx", id=pending.request_id, line=pending.line.decode("ascii").rstrip("\n"),
                  attempt=pending.attempts, internal=pending.internal)

    def _pump_rx(self) -> None:
        """Read what arrived (waits up to the port timeout, or until poked) and handle lines."""
        port = self._port
        assert port is not None
        data = port.read(max(1, min(port.in_waiting, 4096)))
        if data:
            self._rx += data
        while True:
            nl = self._rx.find(b"\n")
            if nl < 0:
                if len(self._rx) > 512:  # noise with no newline: drop it
                    self._bad(bytes(self._rx), "no newline in 512 bytes")
                    self._rx.clear()
                return
            raw = bytes(self._rx[:nl])
            del self._rx[: nl + 1]
            if raw.strip(b"\r"):
                self._on_line(raw)

    def _bad(self, raw: bytes, why: str) -> None:
        self.stats["bad_lines"] += 1
        self._log("rx-bad", bytes=raw.decode("latin-1"), error=why)

    def _on_line(self, raw: bytes) -> None:
        # Noise may precede a good line: parse from the last plausible start.
        try:
            msg = P.parse_line(raw)
        except P.ProtocolError as exc:
            msg = None
            for start in (raw.rfind(b"! "), _last_reply_start(raw)):
                if start > 0:
                    try:
                        msg = P.parse_line(raw[start:])
                        self._bad(raw[:start], "noise before a line")
                        break
                    except P.ProtocolError:
                        continue
            if msg is None:
                self._bad(raw, str(exc))
                out = self._out
                if out is not None and out.attempts < self.attempts:
                    self._resend(out)  # the reply may have been the corrupted line
                return
        t_dev = msg.fields.get("t")
        if isinstance(msg, P.Event):
            self.stats["events"] += 1
            self._log("rx", type="event", name=msg.name, line=msg.raw,
                      t_dev_us=int(t_dev) if t_dev else None, fields=msg.fields)
            self._on_event(msg)
            return
        self._log("rx", type="reply", id=msg.request_id, ok=msg.ok, line=msg.raw,
                  t_dev_us=int(t_dev) if t_dev and t_dev.isdigit() else None)
        out = self._out
        if msg.request_id is None:
            # the firmware could not trust a line (checksum, noise): resend what is in flight
            if out is not None and out.attempts < self.attempts:
                self._resend(out)
            return
        if out is None or msg.request_id != out.request_id:
            self.stats["stale_replies"] += 1  # a duplicate answer to a resent request
            return
        self.stats["replies"] += 1
        self._out = None
        self.last_round_trip_s = time.monotonic() - out.sent_at
        if msg.ok:
            self._apply_reply(out.command, msg)
            out.future.set_result(msg)
        elif msg.code == "BUSY" and out.command.verb in ("REC", "TRIG") and not out.internal \
                and time.monotonic() < out.busy_deadline:
            out.attempts = 0
            self._deferred = (time.monotonic() + 0.02, out)
        else:
            out.future.set_exception(RigCommandError(out.command.text, msg.code, msg.message))

    # -- model updates ----------------------------------------------------------------------
    def _set_status(self, status: P.RigStatus) -> None:
        old, self.status = self.status, status
        if old is None or dataclasses.replace(old, t_us=0) != dataclasses.replace(status, t_us=0):
            self._emit(self.status_changed, status)

    def _update(self, **changes: Any) -> None:
        if self.status is not None:
            self._set_status(dataclasses.replace(self.status, **changes))

    def _apply_reply(self, command: P.Command, reply: P.Reply) -> None:
        f = reply.fields
        verb = command.verb
        if verb == "STATUS":
            self._set_status(P.RigStatus.from_reply(reply))
            return
        changes: dict[str, Any] = {}
        if "lights" in f:
            changes["lights"] = P.parse_int(f["lights"])
        if "rec" in f:
            changes["recording"] = P.parse_int(f["rec"])
        if "strobe" in f:
            changes["strobe_running"] = f["strobe"] == "1"
        if "pulses" in f:
            changes["pulses"] = int(f["pulses"])
        if "safe" in f:
            changes["safe_lights"] = P.parse_int(f["safe"])
        if "wdog_ms" in f:
            ms = int(f["wdog_ms"])
            changes.update(wdog_ms=ms, wdog="armed" if ms else "off")
        if verb == "STROBE" and command.text.startswith("STROBE CFG"):
            _, _, fm, w, p, n = command.text.split()
            changes.update(freq_mhz=int(fm), width_us=int(w), phase_us=int(p), count=int(n))
        if verb == "TRIG" and "low" in f:
            self.trigger_active_low = P.parse_int(f["low"])
            if command.text.startswith("TRIG SHAPE"):
                parts = command.text.split()
                sel = parts[2]
                cams = range(1, P.N_CAMERAS + 1) if sel == "ALL" else [int(x) for x in sel.split(",")]
                for c in cams:
                    if len(self.trigger_widths_ms) >= c:
                        self.trigger_widths_ms[c - 1] = int(parts[3])
        if changes:
            self._update(**changes)

    def _on_event(self, ev: P.Event) -> None:
        f = ev.fields
        if ev.name == "BOOT":
            self._emit(self.event_received, ev)
            if self._handshaking:  # a board that resets when its port opens (Uno + DTR)
                return
            raise _LinkLost("the board rebooted (power or reset); its state was lost")
        if ev.name == "STROBE ON":
            self._update(strobe_running=True, pulses=0)
        elif ev.name == "STROBE OFF":
            self._update(strobe_running=False, pulses=int(f.get("pulses", 0)))
        elif ev.name == "TRIG" and "rec" in f:
            self._update(recording=P.parse_int(f["rec"]))
        elif ev.name == "SAFE":
            self._update(lights=P.parse_int(f.get("lights", "0")), triggering=0)
        elif ev.name == "WDOG":
            self._update(wdog="tripped")
        self._emit(self.event_received, ev)


def _last_reply_start(raw: bytes) -> int:
    """Index where a reply ``<digits> OK|ERR`` or ``- ERR`` starts after noise, or -1."""
    best = -1
    for marker in (b" OK", b" ERR"):
        i = raw.rfind(marker)
        if i <= 0:
            continue
        j = i
        while j > 0 and raw[j - 1:j].isdigit():
            j -= 1
        if j < i:
            best = max(best, j)
        elif raw[i - 1:i] == b"-":
            best = max(best, i - 1)
    return best
