"""Rig control panel: the connection, lights, strobe, cameras, takes and rig log widgets, bound.

Threads: the :class:`~studio.rig.client.RigClient` owns the serial port on its own thread, the
:class:`~studio.rig.takes.TakeRunner` runs a take's sequence on a thread of its own; both emit
psygnal signals there, which :class:`_Bridge` re-emits as Qt signals delivered queued on the GUI
thread — every slot here runs on the GUI thread and no widget ever waits on the port.

The rig log goes into the open session (``rig-log.jsonl``, the manifest's), and each take is
written into the session's take list when it starts and when it stops
(:meth:`studio.app.studio.StudioModel.take_recorded`); without a session it goes to the app-data
folder. Shortcuts (whole window): F5 start take, F6 stop take.
"""

from __future__ import annotations

import time
from concurrent.futures import Future
from pathlib import Path

from PySide6.QtCore import QObject, QStandardPaths, Qt, QTimer, Signal
from PySide6.QtGui import QKeySequence, QShortcut
from PySide6.QtWidgets import QHBoxLayout, QMessageBox, QVBoxLayout, QWidget

from studio.gui.rig.cameras import CamerasBox
from studio.gui.rig.connection import EMULATOR_CHOICE, ConnectionBar
from studio.gui.rig.lights import LightsBox
from studio.gui.rig.log_view import RigLogView
from studio.gui.rig.strobe import StrobeBox
from studio.gui.rig.takes import TakeBox
from studio.gui.rig.widgets import rig_kind
from studio.rig import protocol as P
from studio.rig.client import RigClient
from studio.rig.config import RigConfig, RigConfigError, load_config
from studio.rig.riglog import RigLog
from studio.rig.takes import ClientLink, TakeError, TakePlan, TakeRunner

__all__ = ["RigPanel", "EMULATOR_CHOICE"]


class _Bridge(QObject):
    """Client and runner signals (their threads) → Qt signals (queued onto the GUI thread)."""

    state = Signal(str, str)
    status = Signal(object)
    event = Signal(object)
    logline = Signal(object)
    done = Signal(object, object)  # (callback, future)
    emulator_ready = Signal(object)  # FirmwareEmulator or Exception
    take_state = Signal(str)
    take_started = Signal(object)
    take_stopped = Signal(object)
    take_failed = Signal(str)


class RigPanel(QWidget):
    """The rig panel (see the module docstring). ``client`` is None until connected."""

    def __init__(self, window=None, config: RigConfig | None = None, log_dir: str | Path | None = None):
        super().__init__()
        self.window_ = window
        self.setObjectName("rig-panel")
        try:
            self.config = config or load_config()
        except (RigConfigError, FileNotFoundError) as exc:
            raise RuntimeError(f"rig panel: {exc}") from exc
        self.studio = getattr(window, "studio", None)     # studio.app.studio.StudioModel
        self.log_dir = Path(log_dir) if log_dir else self._default_log_dir(window)
        self.client: RigClient | None = None
        self.runner: TakeRunner | None = None
        self.emulator = None
        self.state = "disconnected"
        self.status: P.RigStatus | None = None
        self.errors: list[str] = []
        self._take_start: dict | None = None
        self._blink = False
        self._confirm: QMessageBox | None = None
        b = self._bridge = _Bridge(self)
        b.state.connect(self._on_state)
        b.status.connect(self._on_status)
        b.event.connect(self._on_event)
        b.done.connect(lambda cb, fut: cb(fut))
        b.emulator_ready.connect(self._on_emulator_ready)
        b.take_state.connect(self._on_take_state)
        b.take_started.connect(self._on_take_started)
        b.take_stopped.connect(self._on_take_stopped)
        b.take_failed.connect(lambda msg: self._error("Take", msg))
        self._build()
        b.logline.connect(self.log.record)
        self._set_enabled(False)
        self._tick = QTimer(self)
        self._tick.timeout.connect(self._on_tick)
        self._tick.start(250)
        QShortcut(QKeySequence("F5"), self, self.start_take, context=Qt.ShortcutContext.WindowShortcut)
        QShortcut(QKeySequence("F6"), self, self.stop_take, context=Qt.ShortcutContext.WindowShortcut)
        if self.studio is not None:
            self.studio.session_opened.connect(self._session_opened)
            self.studio.session_changed.connect(self._session_opened)
        self._session_opened(self.studio.session if self.studio else None)

    @staticmethod
    def _default_log_dir(window) -> Path:
        settings = getattr(window, "settings", None)
        value = settings.value("rig/log_dir") if settings is not None else None
        if value:
            return Path(str(value))
        base = QStandardPaths.writableLocation(QStandardPaths.StandardLocation.AppDataLocation)
        return Path(base or Path.home() / ".local/share/six-primary-studio") / "rig-logs"

    # -- layout ----------------------------------------------------------------------------
    def _build(self) -> None:
        self.connection = ConnectionBar(self.config.port)
        self.connection.connect_requested.connect(self.connect_rig)
        self.connection.disconnect_requested.connect(self.disconnect_rig)
        self.lights = LightsBox(self.config)
        self.lights.light_requested.connect(self.set_light)
        self.strobe = StrobeBox(self.config)
        self.strobe.start_requested.connect(self.start_strobe)
        self.strobe.stop_requested.connect(self.stop_strobe)
        self.cameras = CamerasBox(self.config)
        self.cameras.record_requested.connect(self.record)
        self.takes = TakeBox()
        self.takes.start_requested.connect(lambda *a: self.start_take(*a))
        self.takes.stop_requested.connect(self.stop_take)
        self.log = RigLogView()
        root = QVBoxLayout(self)
        root.setContentsMargins(6, 6, 6, 6)
        root.setSpacing(4)
        root.addWidget(self.connection)
        root.addWidget(self.takes)
        mid = QHBoxLayout()
        mid.addWidget(self.lights, 3)
        mid.addWidget(self.strobe, 2)
        root.addLayout(mid)
        root.addWidget(self.cameras)
        root.addWidget(self.log, 1)
        self._controls = [*self.lights.controls, *self.strobe.controls, *self.cameras.controls]
        # names the tests and scripts use
        self.port_combo, self.connect_button = self.connection.port_combo, self.connection.connect_button
        self.lamp, self.detail_label = self.connection.lamp, self.connection.detail_label
        self.light_buttons, self.all_on, self.all_off = self.lights.buttons, self.lights.all_on, self.lights.all_off
        self.width_spin, self.strobe_start_button = self.strobe.width_spin, self.strobe.start_button
        self.strobe_label = self.strobe.label
        self.camera_tiles = self.cameras.tiles
        self.take_name, self.take_expression = self.takes.name, self.takes.expression
        self.start_take_button, self.stop_take_button = self.takes.start_button, self.takes.stop_button
        self.take_clock = self.takes.banner
        self.log_view = self.log.view

    def refresh_ports(self) -> None:
        self.connection.refresh_ports()

    # -- the session ------------------------------------------------------------------------
    def _session_opened(self, session) -> None:
        """Takes and the rig log follow the open session."""
        if self.studio is None or session is None:
            self.takes.show_takes([])
            if not self.take_name.text():
                self.take_name.setText("take-001")
            return
        self.takes.show_takes(session.manifest.takes)
        names = [t.name for t in session.manifest.takes]
        if (self.runner is None or not self.runner.busy) and (not self.take_name.text() or self.take_name.text() in names):
            self.take_name.setText(self.studio.next_take_name())
        if self.client is not None:
            self._attach_log(self.client)

    def _log_target(self) -> Path:
        if self.studio is not None and self.studio.session is not None:
            return self.studio.rig_log_path()
        self.log_dir.mkdir(parents=True, exist_ok=True)
        return self.log_dir / time.strftime("rig-%Y%m%d-%H%M%S.jsonl")

    def _attach_log(self, client: RigClient) -> None:
        target = self._log_target()
        if client.log is not None and Path(client.log.path) == Path(target):
            return
        old, client.log = client.log, RigLog(target)   # the client writes to whichever it finds
        if old is not None:
            old.close()
        self.log.path_label.setText(f"→ {target}")

    # -- connection ------------------------------------------------------------------------
    def connect_rig(self, url: str) -> None:
        """Connect to ``url`` in the background (or start the simavr emulator first)."""
        if self.client is not None:
            self.disconnect_rig(confirmed=True)
        if url == EMULATOR_CHOICE:
            self._start_emulator()
            return
        if not url:
            self._error("Rig", "no port given")
            return
        client = RigClient(url, watchdog_ms=self.config.watchdog_ms, safe_lights=self.config.safe_lights or None,
                           log=None, expected_pins=self.config.expected_pins())
        self._attach_log(client)
        b = self._bridge
        client.state_changed.connect(b.state.emit)
        client.status_changed.connect(b.status.emit)
        client.event_received.connect(b.event.emit)
        client.line_logged.connect(b.logline.emit)
        runner = TakeRunner(ClientLink(client))
        runner.state_changed.connect(b.take_state.emit)
        runner.take_started.connect(b.take_started.emit)
        runner.take_stopped.connect(b.take_stopped.emit)
        runner.take_failed.connect(b.take_failed.emit)
        self.client, self.runner = client, runner
        emulated = self.emulator is not None or url in self.connection.emulator_links
        self.connection.badge.show_kind(rig_kind(url, emulated))
        self.connection.set_connected(True, url)
        bridge = getattr(self.window_, "engine_bridge", None)
        if bridge is not None:   # starting a thread waits for the OS to run it: not on the GUI thread
            bridge.submit(lambda ctx: client.start(), name=f"connect {url}")
        else:
            client.start()

    def disconnect_rig(self, confirmed: bool = False) -> None:
        """Safe state, then close — on the client's thread. Mid-take the operator is asked first."""
        if not confirmed and self.runner is not None and self.runner.busy:
            self._ask("Disconnect during a take?",
                      f"Take {self.take_name.text() or '(unnamed)'} is {self.runner.state.value}. Disconnecting "
                      "stops the strobe and the recording (safe state).", lambda: self.disconnect_rig(True))
            return
        client, self.client, self.runner = self.client, None, None
        if client is not None:
            # it closes on its own thread (SAFE NOW is in the rig log); the panel stops listening
            # now, as it may be deleted before the client is done
            for sig in (client.state_changed, client.status_changed, client.event_received, client.line_logged):
                sig.disconnect()
            client.close(timeout=0)
        self._take_start = None
        self.connection.set_connected(False)
        self.connection.badge.show_kind("none")
        self._on_state("disconnected", "")
        if self.emulator is not None:
            self.emulator.stop()
            self.emulator = None

    def _ask(self, title: str, text: str, on_yes) -> QMessageBox:
        """A confirmation that never blocks the event loop (the rig keeps being served)."""
        box = QMessageBox(QMessageBox.Icon.Warning, title, text,
                          QMessageBox.StandardButton.Yes | QMessageBox.StandardButton.Cancel, self)
        box.setDefaultButton(QMessageBox.StandardButton.Cancel)
        box.setWindowModality(Qt.WindowModality.WindowModal)
        box.finished.connect(lambda r: on_yes() if r == QMessageBox.StandardButton.Yes else None)
        box.open()
        self._confirm = box
        return box

    def busy_reason(self) -> str:
        """Why closing the window now would interrupt something ("" if nothing would be)."""
        if self.runner is not None and self.runner.busy:
            return f"take {self.take_name.text() or '(unnamed)'} is {self.runner.state.value}"
        return ""

    def _start_emulator(self) -> None:
        from studio.rig.emulator import FirmwareEmulator

        self._on_state("connecting", "building and starting the firmware emulator…")
        self.connect_button.setEnabled(False)
        emu = FirmwareEmulator(speed=1.0)

        def job(ctx):
            ctx.progress(0.1, "building firmware and simavr harness")
            return emu.start()

        bridge = getattr(self.window_, "engine_bridge", None)
        if bridge is not None:
            jb = bridge.submit(job, name="Rig emulator (simavr)")
            jb.finished.connect(lambda result: self._bridge.emulator_ready.emit(result))
            jb.failed.connect(lambda msg, tb: self._bridge.emulator_ready.emit(RuntimeError(msg)))
        else:
            import threading

            def run():
                try:
                    self._bridge.emulator_ready.emit(emu.start())
                except Exception as exc:
                    self._bridge.emulator_ready.emit(exc)

            threading.Thread(target=run, daemon=True).start()

    def _on_emulator_ready(self, result) -> None:
        self.connect_button.setEnabled(True)
        if isinstance(result, Exception):
            self._on_state("fault", str(result))
            self._error("Rig emulator", str(result))
            return
        self.emulator = result
        self.connect_rig(result.port)

    def shutdown(self) -> None:
        """Called by the main window on close: safe state, port closed, emulator stopped."""
        self._tick.stop()
        self.disconnect_rig(confirmed=True)

    # -- commands --------------------------------------------------------------------------
    def _submit(self, command: P.Command, what: str) -> Future | None:
        if self.client is None:
            self._error(what, "not connected")
            return None
        fut = self.client.submit(command)
        fut.add_done_callback(lambda f: self._bridge.done.emit(lambda f2: self._finished(what, f2), f))
        return fut

    def _finished(self, what: str, fut: Future) -> None:
        exc = fut.exception()
        if exc is None:
            return
        self._error(what, str(exc))
        if self.status is not None:  # undo optimistic toggles: show the rig's real state
            self._on_status(self.status)

    def _error(self, what: str, message: str) -> None:
        self.errors.append(f"{what}: {message}")
        self.log.append(f"✖ {what}: {message}", "#f85149")
        if self.window_ is not None and hasattr(self.window_, "statusBar"):
            self.window_.statusBar().showMessage(f"{what}: {message}", 10000)

    def set_light(self, sel, on: bool) -> None:
        self._submit(P.light(sel, on), "Lights")

    def start_strobe(self) -> None:
        try:
            cmd = self.strobe.command()
        except ValueError as exc:
            self._error("Strobe", str(exc))
            return
        if self.status is not None and self.status.strobe_running:
            self._submit(P.strobe_start(), "Strobe")
            return
        fut = self._submit(cmd, "Strobe")
        if fut is not None:
            fut.add_done_callback(lambda f: f.exception() is None and self._submit(P.strobe_start(), "Strobe"))

    def stop_strobe(self) -> None:
        self._submit(P.strobe_stop(), "Strobe")

    def record(self, sel, start: bool) -> None:
        self._submit(P.rec_start(sel) if start else P.rec_stop(sel), "Record")

    # -- takes -------------------------------------------------------------------------------
    def start_take(self, name: str | None = None, expression: str | None = None, lead_s: float | None = None,
                   tail_s: float | None = None) -> None:
        """The take sequence (:mod:`studio.rig.takes`) with the panel's strobe settings, off the
        GUI thread; refused while a take runs or the rig is not ready."""
        if self.client is None or self.runner is None or self.state not in ("ready", "busy"):
            self._error("Start take", f"rig is {self.state}")
            return
        if self.runner.busy:
            self._error("Start take", f"a take is {self.runner.state.value}")
            return
        try:
            plan = TakePlan(self.take_name.text().strip() if name is None else name,
                            self.take_expression.currentText().strip() if expression is None else expression,
                            self.strobe.settings(), lead_s=self.takes.lead.value() if lead_s is None else lead_s,
                            tail_s=self.takes.tail.value() if tail_s is None else tail_s)
            self.runner.start_async(plan)
        except (ValueError, TakeError) as exc:
            self._error("Start take", str(exc))

    def stop_take(self) -> None:
        if self.runner is None:
            self._error("Stop take", "not connected")
            return
        self.runner.stop_async()

    def _on_take_state(self, state: str) -> None:
        connected = self.state in ("ready", "busy")
        self.takes.show_state(state, self._clock(), connected)
        self._show_rec_frame(state in ("starting", "recording", "stopping"))

    def _on_take_started(self, record) -> None:
        rec = {"t": time.time(), **record.fields()}
        self._take_start = rec
        self._write_take(rec)

    def _on_take_stopped(self, record) -> None:
        start, self._take_start = self._take_start, None
        if start is None:
            return
        # the next name at once (an operator may press F5 before the manifest write is done)
        from studio.app.studio import next_take_name

        taken = [t.name for t in self.studio.session.manifest.takes] if self.studio and self.studio.session else []
        self.take_name.setText(next_take_name(taken + [start.get("name") or self.take_name.text()]))
        if self.studio is not None and self.studio.session is not None:
            self._write_take(start, {"t": time.time(), **record.fields()})

    def _write_take(self, start: dict, stop: dict | None = None) -> None:
        """The take into the open session's manifest — in the engine (a locked read and an atomic,
        fsynced write: tens to hundreds of ms on a busy disk); the take list follows when done."""
        studio = self.studio
        bridge = getattr(self.window_, "engine_bridge", None)
        if studio is None or studio.session is None:
            return
        if bridge is None:
            studio.take_recorded(start, stop)
            return
        job = bridge.create(lambda ctx: studio.write_take(start, stop),
                            name=f"take {start.get('name') or '(unnamed)'} → session")
        job.finished.connect(lambda _take: studio.session_changed.emit(studio.session))
        job.failed.connect(lambda msg, _tb: self._error("Take", f"not written into the session: {msg}"))
        bridge.start(job)

    def _clock(self) -> str:
        t0 = self.runner.started_at if self.runner is not None else None
        if t0 is None:
            return ""
        el = time.monotonic() - t0
        return f"{int(el // 60):02d}:{el % 60:04.1f}"

    def _show_rec_frame(self, on: bool) -> None:
        """While a take runs the take box is framed red: no one mistakes it for idle. (Styling the
        whole panel restyles every child: 40 ms of GUI thread per change.)"""
        self.takes.setStyleSheet("QGroupBox { border: 3px solid #da3633; border-radius: 4px; margin-top: 6px; }"
                                 if on else "")

    # -- updates (GUI thread) --------------------------------------------------------------
    def _set_enabled(self, on: bool) -> None:
        for w in self._controls:
            w.setEnabled(on)
        state = self.runner.state.value if self.runner is not None else "idle"
        self.takes.show_state(state, self._clock(), on)

    def _on_state(self, state: str, detail: str) -> None:
        reconnecting = state == "connecting" and self.state == "fault"
        self.connection.show_state(state, detail, reconnecting)
        if reconnecting:
            return   # keep showing the fault until the rig is back
        self.state = state
        live = state in ("ready", "busy")
        self._set_enabled(live)
        if not live:
            self._show_unknown()

    def _show_unknown(self) -> None:
        """Not connected: no rig state at all rather than a stale one (re-read on connect)."""
        self.status = None
        self.lights.show_lights(None)
        self.cameras.show_status(None)
        self.strobe.show_status(None, self._blink)

    def _on_status(self, status: P.RigStatus) -> None:
        self.status = status
        self.lights.show_lights(status.light_on)
        self.cameras.show_status(status)
        self.strobe.show_status(status, self._blink)

    def _on_event(self, ev: P.Event) -> None:
        if ev.name in ("WDOG", "SAFE") and ev.fields.get("reason") != "cmd":
            self.log.append(f"⚠ {ev.name}: {ev.raw}", "#f85149")

    def _on_tick(self) -> None:
        self._blink = not self._blink
        if self.status is not None and self.status.strobe_running:
            self.strobe.show_status(self.status, self._blink)
        if self.runner is not None and self.runner.state.value == "recording":
            self.takes.show_state("recording", self._clock(), True)
