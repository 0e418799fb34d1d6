"""Rig control panel: connection, the nine LED panels, strobe, the eight cameras, takes, rig log.

Threads: the :class:`~studio.rig.client.RigClient` owns the serial port on its own thread and
emits psygnal signals there; :class:`_Bridge` re-emits them as Qt signals, delivered queued on the
GUI thread, so every slot here runs on the GUI thread. Commands are submitted as Futures whose
completion also comes back through the bridge: no widget ever waits on the port.

Shortcuts (whole window): F5 start take, F6 stop take.
"""

from __future__ import annotations

import time
from concurrent.futures import Future
from pathlib import Path

from PySide6.QtCore import QObject, QStandardPaths, Qt, QTimer, Signal
from PySide6.QtGui import QFont, QKeySequence, QShortcut
from PySide6.QtWidgets import (QCheckBox, QComboBox, QDoubleSpinBox, QFrame, QGridLayout,
                               QGroupBox, QHBoxLayout, QLabel, QLineEdit, QPlainTextEdit,
                               QPushButton, QSizePolicy, QSpinBox, QVBoxLayout, QWidget)

from studio.rig import protocol as P
from studio.rig.client import RigClient
from studio.rig.config import RigConfig, RigConfigError, load_config
from studio.rig.discovery import SIM_URL, discover

EMULATOR_CHOICE = "emulator: real firmware in simavr"
STATE_COLOURS = {"ready": "#2ea043", "busy": "#d29922", "connecting": "#388bfd",
                 "fault": "#f85149", "absent": "#8b949e", "closed": "#8b949e",
                 "disconnected": "#8b949e"}
EXPRESSIONS = ["neutral", "smile", "frown", "anger", "disgust", "fear", "surprise", "sadness",
               "talking", "after exercise"]


class _Bridge(QObject):
    """Client signals (client thread) → Qt signals (queued onto the GUI thread)."""

    state = Signal(str, str)
    status = Signal(object)
    event = Signal(object)
    logline = Signal(object)
    done = Signal(object, object)  # (callback, future)
    emulator_ready = Signal(object)  # FirmwareEmulator or Exception


def _dot(colour: str, size: int = 14) -> str:
    return (f"background:{colour}; border-radius:{size // 2}px; min-width:{size}px; "
            f"max-width:{size}px; min-height:{size}px; max-height:{size}px;")


class _Lamp(QLabel):
    def __init__(self, colour: str = "#8b949e", size: int = 14):
        super().__init__()
        self._size = size
        self.set(colour)

    def set(self, colour: str) -> None:
        self.setStyleSheet(_dot(colour, self._size))


class CameraTile(QFrame):
    """One camcorder: name, filter tag, record state lamp, per-camera record toggle."""

    def __init__(self, number: int, name: str, filtered: bool, pin: str):
        super().__init__()
        self.number = number
        self.setFrameShape(QFrame.Shape.StyledPanel)
        self.setObjectName(f"camera-{number}")
        lay = QVBoxLayout(self)
        lay.setContentsMargins(6, 4, 6, 4)
        lay.setSpacing(2)
        top = QHBoxLayout()
        self.lamp = _Lamp("#30363d", 12)
        title = QLabel(f"<b>C{number}</b> {name}")
        title.setToolTip(f"camera {number}, trigger on {pin}")
        top.addWidget(self.lamp)
        top.addWidget(title, 1)
        lay.addLayout(top)
        self.state_label = QLabel("idle" + ("  · filter" if filtered else ""))
        self.state_label.setStyleSheet("color:#8b949e;")
        lay.addWidget(self.state_label)
        self.button = QPushButton("Record")
        self.button.setCheckable(True)
        self.button.setToolTip(f"start/stop recording on camera {number} only")
        lay.addWidget(self.button)
        self.filtered = filtered

    def show_unknown(self) -> None:
        self.lamp.set("#30363d")
        self.state_label.setText("? unknown" + ("  · filter" if self.filtered else ""))
        self.state_label.setStyleSheet("color:#8b949e;")
        self.button.blockSignals(True)
        self.button.setChecked(False)
        self.button.setText("Record")
        self.button.blockSignals(False)

    def show_state(self, recording: bool, triggering: bool) -> None:
        self.lamp.set("#f85149" if recording else "#30363d")
        extra = "  · filter" if self.filtered else ""
        self.state_label.setText(("● REC" if recording else "idle") +
                                 ("  · pulse" if triggering else "") + extra)
        self.state_label.setStyleSheet("color:#f85149; font-weight:bold;" if recording
                                       else "color:#8b949e;")
        self.button.blockSignals(True)
        self.button.setChecked(recording)
        self.button.setText("Stop" if recording else "Record")
        self.button.blockSignals(False)


class RigPanel(QWidget):
    """The rig panel (see the module docstring). ``client`` is None until connected."""

    def __init__(self, window=None, config: RigConfig | None = None,
                 log_dir: str | Path | None = None):
        super().__init__()
        self.window_ = window
        self.setObjectName("rig-panel")
        try:
            self.config = config or load_config()
        except (RigConfigError, FileNotFoundError) as exc:  # fall back to nothing fancy
            raise RuntimeError(f"rig panel: {exc}") from exc
        self.log_dir = Path(log_dir) if log_dir else self._default_log_dir(window)
        self.client: RigClient | None = None
        self.emulator = None
        self.state = "disconnected"
        self.status: P.RigStatus | None = None
        self.errors: list[str] = []
        self.take_started: float | None = None
        self._internal_ids: set[int] = set()
        self._bridge = _Bridge(self)
        self._bridge.state.connect(self._on_state)
        self._bridge.status.connect(self._on_status)
        self._bridge.event.connect(self._on_event)
        self._bridge.logline.connect(self._on_logline)
        self._bridge.done.connect(lambda cb, fut: cb(fut))
        self._bridge.emulator_ready.connect(self._on_emulator_ready)
        self._build()
        self._set_enabled(False)
        self._tick = QTimer(self)
        self._tick.timeout.connect(self._on_tick)
        self._tick.start(250)
        self._blink = False
        QShortcut(QKeySequence("F5"), self, self.start_take,
                  context=Qt.ShortcutContext.WindowShortcut)
        QShortcut(QKeySequence("F6"), self, self.stop_take,
                  context=Qt.ShortcutContext.WindowShortcut)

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
        root = QVBoxLayout(self)
        root.setContentsMargins(6, 6, 6, 6)
        root.setSpacing(6)

        # connection
        conn = QHBoxLayout()
        self.lamp = _Lamp(STATE_COLOURS["disconnected"], 18)
        self.state_label = QLabel("<b>Disconnected</b>")
        self.state_label.setMinimumWidth(110)
        self.detail_label = QLabel("choose a port and connect")
        self.detail_label.setStyleSheet("color:#8b949e;")
        self.detail_label.setSizePolicy(QSizePolicy.Policy.Ignored, QSizePolicy.Policy.Preferred)
        self.port_combo = QComboBox()
        self.port_combo.setEditable(True)
        self.port_combo.setMinimumWidth(230)
        self.port_combo.setToolTip("serial port URL: /dev/ttyACM0, an emulator pty, "
                                   "socket://host:port or sim://NAME")
        self.refresh_ports()
        self.refresh_button = QPushButton("↻")
        self.refresh_button.setToolTip("look for ports again")
        self.refresh_button.setFixedWidth(30)
        self.refresh_button.clicked.connect(self.refresh_ports)
        self.connect_button = QPushButton("Connect")
        self.connect_button.clicked.connect(self._toggle_connection)
        conn.addWidget(self.lamp)
        conn.addWidget(self.state_label)
        conn.addWidget(self.port_combo)
        conn.addWidget(self.refresh_button)
        conn.addWidget(self.connect_button)
        root.addLayout(conn)
        root.addWidget(self.detail_label)

        mid = QHBoxLayout()
        # lights
        lights = QGroupBox("Lights — 9 LED panels")
        grid = QGridLayout(lights)
        self.light_buttons: dict[int, QPushButton] = {}
        for panel in self.config.panels:
            b = QPushButton(f"{panel.number}\n{panel.name}")
            b.setCheckable(True)
            b.setMinimumHeight(44)
            b.setToolTip(f"panel {panel.number} ({panel.name}), enable on {panel.pin}")
            b.setObjectName(f"light-{panel.number}")
            b.setStyleSheet("QPushButton:checked { background:#f2cc60; color:#1f2328; "
                            "font-weight:bold; }")
            b.clicked.connect(lambda checked, n=panel.number: self.set_light(n, checked))
            grid.addWidget(b, (panel.number - 1) // 3, (panel.number - 1) % 3)
            self.light_buttons[panel.number] = b
        self.all_on = QPushButton("All on")
        self.all_off = QPushButton("All off")
        self.all_on.clicked.connect(lambda: self.set_light("all", True))
        self.all_off.clicked.connect(lambda: self.set_light("all", False))
        grid.addWidget(self.all_on, 3, 0)
        grid.addWidget(self.all_off, 3, 1)
        mid.addWidget(lights, 3)

        # strobe
        strobe = QGroupBox("Strobe — camera sync")
        form = QGridLayout(strobe)
        self.preset_combo = QComboBox()
        self.preset_combo.addItems(list(self.config.presets))
        self.preset_combo.setCurrentText(self.config.default_preset)
        self.preset_combo.currentTextChanged.connect(self._apply_preset)
        self.freq_spin = QDoubleSpinBox()
        self.freq_spin.setRange(1.0, 200.0)
        self.freq_spin.setDecimals(3)
        self.freq_spin.setSuffix(" Hz")
        self.width_spin = QSpinBox()
        self.width_spin.setRange(P.WIDTH_US_MIN, 500_000)
        self.width_spin.setSuffix(" µs")
        self.phase_spin = QSpinBox()
        self.phase_spin.setRange(0, 999_999)
        self.phase_spin.setSuffix(" µs")
        self.count_spin = QSpinBox()
        self.count_spin.setRange(0, P.COUNT_MAX)
        self.count_spin.setSpecialValueText("until stopped")
        for row, (label, w) in enumerate([("Preset", self.preset_combo), ("Frequency", self.freq_spin),
                                          ("Pulse width", self.width_spin), ("Phase", self.phase_spin),
                                          ("Pulses", self.count_spin)]):
            form.addWidget(QLabel(label), row, 0)
            form.addWidget(w, row, 1, 1, 2)
        self.strobe_start_button = QPushButton("Start strobe")
        self.strobe_stop_button = QPushButton("Stop strobe")
        self.strobe_start_button.clicked.connect(self.start_strobe)
        self.strobe_stop_button.clicked.connect(self.stop_strobe)
        form.addWidget(self.strobe_start_button, 5, 1)
        form.addWidget(self.strobe_stop_button, 5, 2)
        ind = QHBoxLayout()
        self.strobe_lamp = _Lamp("#30363d", 16)
        self.strobe_label = QLabel("strobe off")
        f = QFont()
        f.setBold(True)
        self.strobe_label.setFont(f)
        ind.addWidget(self.strobe_lamp)
        ind.addWidget(self.strobe_label, 1)
        form.addLayout(ind, 6, 0, 1, 3)
        mid.addWidget(strobe, 2)
        root.addLayout(mid)
        self._apply_preset(self.config.default_preset)

        # cameras
        cams = QGroupBox("Cameras — 4 stereo pairs")
        cl = QVBoxLayout(cams)
        pairs_row = QHBoxLayout()
        self.camera_tiles: dict[int, CameraTile] = {}
        for pair, members in self.config.pairs().items():
            box = QGroupBox(f"Pair {pair}")
            bl = QHBoxLayout(box)
            bl.setContentsMargins(4, 4, 4, 4)
            for cam in members:
                short = cam.name.replace(f"pair {pair} ", "").replace(" (filter)", "")
                tile = CameraTile(cam.number, short, cam.filtered, cam.pin)
                tile.button.clicked.connect(lambda checked, n=cam.number: self.record(n, checked))
                bl.addWidget(tile)
                self.camera_tiles[cam.number] = tile
            pairs_row.addWidget(box)
        cl.addLayout(pairs_row)
        row = QHBoxLayout()
        self.record_all_button = QPushButton("● Record all")
        self.stop_all_button = QPushButton("■ Stop all")
        self.record_all_button.clicked.connect(lambda: self.record("all", True))
        self.stop_all_button.clicked.connect(lambda: self.record("all", False))
        row.addStretch(1)
        row.addWidget(self.record_all_button)
        row.addWidget(self.stop_all_button)
        cl.addLayout(row)
        root.addWidget(cams)

        # takes
        take = QGroupBox("Take")
        tl = QHBoxLayout(take)
        self.take_name = QLineEdit()
        self.take_name.setPlaceholderText("take name, e.g. t012")
        self.take_expression = QComboBox()
        self.take_expression.setEditable(True)
        self.take_expression.addItems(EXPRESSIONS)
        self.start_take_button = QPushButton("▶ Start take  (F5)")
        self.stop_take_button = QPushButton("■ Stop take  (F6)")
        self.start_take_button.setStyleSheet("QPushButton { font-weight:bold; padding:6px 12px; }")
        self.stop_take_button.setStyleSheet("QPushButton { font-weight:bold; padding:6px 12px; }")
        self.start_take_button.setToolTip("strobe on, then record on all cameras")
        self.stop_take_button.setToolTip("stop recording on all cameras, then strobe off")
        self.start_take_button.clicked.connect(self.start_take)
        self.stop_take_button.clicked.connect(self.stop_take)
        self.take_clock = QLabel("no take")
        self.take_clock.setMinimumWidth(120)
        self.take_clock.setStyleSheet("font-family:monospace; font-size:14px;")
        tl.addWidget(QLabel("Name"))
        tl.addWidget(self.take_name, 2)
        tl.addWidget(QLabel("Expression"))
        tl.addWidget(self.take_expression, 2)
        tl.addWidget(self.start_take_button)
        tl.addWidget(self.stop_take_button)
        tl.addWidget(self.take_clock)
        root.addWidget(take)

        # log
        logbox = QGroupBox("Rig log")
        ll = QVBoxLayout(logbox)
        head = QHBoxLayout()
        self.log_path_label = QLabel("")
        self.log_path_label.setStyleSheet("color:#8b949e;")
        self.show_heartbeats = QCheckBox("show heartbeats")
        head.addWidget(self.log_path_label, 1)
        head.addWidget(self.show_heartbeats)
        ll.addLayout(head)
        self.log_view = QPlainTextEdit()
        self.log_view.setReadOnly(True)
        self.log_view.setMaximumBlockCount(2000)
        self.log_view.setStyleSheet("font-family:monospace; font-size:11px;")
        self.log_view.setMinimumHeight(120)
        ll.addWidget(self.log_view)
        root.addWidget(logbox, 1)

        self._controls = [*self.light_buttons.values(), self.all_on, self.all_off,
                          self.strobe_start_button, self.strobe_stop_button, self.record_all_button,
                          self.stop_all_button, self.start_take_button, self.stop_take_button,
                          *(t.button for t in self.camera_tiles.values())]

    def _apply_preset(self, name: str) -> None:
        preset = self.config.presets.get(name)
        if preset is None:
            return
        self.freq_spin.setValue(preset.freq_hz)
        self.width_spin.setValue(preset.width_us)
        self.phase_spin.setValue(preset.phase_us)
        self.count_spin.setValue(preset.count)

    def refresh_ports(self) -> None:
        current = self.port_combo.currentText()
        self.port_combo.clear()
        for cand in discover():  # (cheap: reads sysfs)
            self.port_combo.addItem(cand.url, cand.description)
            self.port_combo.setItemData(self.port_combo.count() - 1, cand.description,
                                        Qt.ItemDataRole.ToolTipRole)
        self.port_combo.addItem(EMULATOR_CHOICE, "build and run the real firmware in simavr")
        cands = discover()
        best = next((c.url for c in cands if c.kind in ("arduino", "usb-serial", "emulator")),
                    SIM_URL)  # a bare /dev/ttyS0 is never the rig: offer the emulator instead
        self.port_combo.setCurrentText(current or self.config.port or best)

    # -- connection ------------------------------------------------------------------------
    def _toggle_connection(self) -> None:
        if self.client is not None:
            self.disconnect_rig()
        else:
            self.connect_rig(self.port_combo.currentText().strip())

    def connect_rig(self, url: str) -> None:
        """Connect to ``url`` in the background (or start the simavr emulator first)."""
        if self.client is not None:
            self.disconnect_rig()
        if url == EMULATOR_CHOICE:
            self._start_emulator()
            return
        if not url:
            self._error("Rig", "no port given")
            return
        self.log_dir.mkdir(parents=True, exist_ok=True)
        log_file = self.log_dir / time.strftime("rig-%Y%m%d-%H%M%S.jsonl")
        client = RigClient(url, watchdog_ms=self.config.watchdog_ms,
                           safe_lights=self.config.safe_lights or None,
                           log=log_file, expected_pins=self.config.expected_pins())
        b = self._bridge
        client.state_changed.connect(b.state.emit)
        client.status_changed.connect(b.status.emit)
        client.event_received.connect(b.event.emit)
        client.line_logged.connect(b.logline.emit)
        self.client = client
        if self.port_combo.currentText() != url:
            self.port_combo.setCurrentText(url)
        self.log_path_label.setText(f"→ {log_file}")
        self.connect_button.setText("Disconnect")
        self.port_combo.setEnabled(False)
        client.start()

    def disconnect_rig(self) -> None:
        """Safe state, then close — on the client's thread: the GUI does not wait for it."""
        client, self.client = self.client, None
        if client is not None:
            # it closes on its own thread (SAFE NOW is in the rig log file); the panel stops
            # listening now, as it may be deleted before the client is done
            for sig in (client.state_changed, client.status_changed, client.event_received,
                        client.line_logged):
                sig.disconnect()
            client.close(timeout=0)
        self.connect_button.setText("Connect")
        self.port_combo.setEnabled(True)
        self._on_state("disconnected", "")
        if self.emulator is not None:
            self.emulator.stop()
            self.emulator = None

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
        self.disconnect_rig()

    # -- commands --------------------------------------------------------------------------
    def _submit(self, command: P.Command, what: str, on_ok=None) -> Future | None:
        if self.client is None:
            self._error(what, "not connected")
            return None
        fut = self.client.submit(command)
        fut.add_done_callback(lambda f: self._bridge.done.emit(
            lambda f2: self._finished(what, f2, on_ok), f))
        return fut

    def _sequence(self, what: str, commands: list[P.Command], on_done=None) -> None:
        """Run commands one after the other; stop at the first failure (reported)."""
        if self.client is None:
            self._error(what, "not connected")
            return
        client = self.client
        replies: list[P.Reply] = []

        def step(i: int) -> None:
            if i == len(commands):
                self._bridge.done.emit(lambda f: on_done and on_done(replies), None)
                return
            fut = client.submit(commands[i])

            def after(f: Future) -> None:
                exc = f.exception()
                if exc is not None:
                    self._bridge.done.emit(lambda f2: self._finished(what, f2, None), f)
                    return
                replies.append(f.result())
                step(i + 1)

            fut.add_done_callback(after)

        step(0)

    def _finished(self, what: str, fut: Future, on_ok) -> None:
        exc = fut.exception()
        if exc is None:
            if on_ok is not None:
                on_ok(fut.result())
            return
        self._error(what, str(exc))
        if self.status is not None:  # undo optimistic toggles: show the rig's real state
            self._on_status(self.status)

    def _error(self, what: str, message: str) -> None:
        self.errors.append(f"{what}: {message}")
        self._append_log(f"✖ {what}: {message}", "#f85149")
        if self.window_ is not None and hasattr(self.window_, "statusBar"):
            self.window_.statusBar().showMessage(f"{what}: {message}", 10000)

    def set_light(self, sel, on: bool) -> None:
        self._submit(P.light(sel, on), "Lights")

    def _strobe_commands(self) -> list[P.Command]:
        cmds = []
        if self.status is None or not self.status.strobe_running:
            cmds.append(P.strobe_cfg(self.freq_spin.value(), self.width_spin.value(),
                                     self.phase_spin.value(), self.count_spin.value()))
        cmds.append(P.strobe_start())
        return cmds

    def start_strobe(self) -> None:
        try:
            cmds = self._strobe_commands()
        except ValueError as exc:
            self._error("Strobe", str(exc))
            return
        self._sequence("Strobe", cmds)

    def stop_strobe(self) -> None:
        self._submit(P.strobe_stop(), "Strobe")

    def record(self, sel, start: bool) -> None:
        self._submit(P.rec_start(sel) if start else P.rec_stop(sel), "Record")

    def start_take(self) -> None:
        """Strobe on (with the panel's settings), then record on all cameras."""
        if self.client is None or self.state not in ("ready", "busy"):
            self._error("Start take", f"rig is {self.state}")
            return
        try:
            cmds = self._strobe_commands() + [P.rec_start("all")]
        except ValueError as exc:
            self._error("Start take", str(exc))
            return
        name, expr = self.take_name.text().strip(), self.take_expression.currentText().strip()
        client = self.client

        def done(replies: list[P.Reply]) -> None:
            self.take_started = time.monotonic()
            client.note_take("start", name, expr, strobe_t_us=replies[-2].fields.get("t"),
                             record_t_us=replies[-1].fields.get("t"))
            self._append_log(f"▶ take {name or '(unnamed)'} · {expr} started", "#2ea043")

        self._sequence("Start take", cmds, done)

    def stop_take(self) -> None:
        """Stop recording on all cameras, then the strobe."""
        if self.client is None:
            self._error("Stop take", "not connected")
            return
        name, expr = self.take_name.text().strip(), self.take_expression.currentText().strip()
        client = self.client

        def done(replies: list[P.Reply]) -> None:
            client.note_take("stop", name, expr, record_t_us=replies[0].fields.get("t"),
                             pulses=replies[1].fields.get("pulses"))
            elapsed = time.monotonic() - self.take_started if self.take_started else 0.0
            self.take_started = None
            self._append_log(f"■ take {name or '(unnamed)'} stopped after {elapsed:.1f} s",
                             "#d29922")

        self._sequence("Stop take", [P.rec_stop("all"), P.strobe_stop()], done)

    # -- updates (GUI thread) --------------------------------------------------------------
    def _set_enabled(self, on: bool) -> None:
        for w in self._controls:
            w.setEnabled(on)

    def _on_state(self, state: str, detail: str) -> None:
        if state == "connecting" and self.state == "fault":
            # a reconnection attempt: keep showing the fault until the rig is back
            self.detail_label.setText(f"reconnecting to {detail}…")
            return
        self.state = state
        self.lamp.set(STATE_COLOURS.get(state, "#8b949e"))
        self.state_label.setText(f"<b>{state.capitalize()}</b>")
        self.detail_label.setText(detail or ("choose a port and connect"
                                             if state == "disconnected" else ""))
        self.detail_label.setToolTip(detail)
        self.detail_label.setStyleSheet("color:#f85149; font-weight:bold;" if state == "fault"
                                        else "color:#8b949e;")
        live = state in ("ready", "busy")
        self._set_enabled(live)
        if not live and state != "connecting":
            self.take_started = None
        if not live:
            self._show_unknown()

    def _show_unknown(self) -> None:
        """Not connected: show no rig state at all rather than a stale one (re-read on connect)."""
        self.status = None
        for b in self.light_buttons.values():
            b.blockSignals(True)
            b.setChecked(False)
            b.blockSignals(False)
        for tile in self.camera_tiles.values():
            tile.show_unknown()
        self.strobe_lamp.set("#30363d")
        self.strobe_label.setText("strobe state unknown — rig not connected")
        self.strobe_label.setStyleSheet("color:#8b949e;")

    def _on_status(self, status: P.RigStatus) -> None:
        self.status = status
        for n, b in self.light_buttons.items():
            b.blockSignals(True)
            b.setChecked(status.light_on(n))
            b.blockSignals(False)
        for n, tile in self.camera_tiles.items():
            tile.show_state(status.camera_recording(n), bool(status.triggering >> (n - 1) & 1))
        self._show_strobe()

    def _show_strobe(self) -> None:
        s = self.status
        if s is None or not s.strobe_running:
            self.strobe_lamp.set("#30363d")
            self.strobe_label.setText("strobe off" + (f" · {s.pulses} flashes last run"
                                                      if s is not None and s.pulses else ""))
            self.strobe_label.setStyleSheet("")
            return
        self.strobe_lamp.set("#f2cc60" if self._blink else "#9e6a03")
        self.strobe_label.setText(f"STROBING {s.freq_hz:.3f} Hz · {s.width_us / 1000:.1f} ms · "
                                  f"{s.pulses} flashes")
        self.strobe_label.setStyleSheet("color:#d29922;")

    def _on_event(self, ev: P.Event) -> None:
        if ev.name in ("WDOG", "SAFE") and ev.fields.get("reason") != "cmd":
            self._append_log(f"⚠ {ev.name}: {ev.raw}", "#f85149")

    def _on_logline(self, rec: dict) -> None:
        kind = rec.get("kind")
        stamp = time.strftime("%H:%M:%S", time.localtime(rec.get("t", time.time())))
        stamp += f".{int((rec.get('t', 0) % 1) * 1000):03d}"
        heart = self.show_heartbeats.isChecked()
        if kind == "tx":
            verb = rec.get("line", "").split("*")[0].split(" ")[1:2]
            if rec.get("internal") and verb in (["STATUS"], ["PING"]):
                self._internal_ids.add(rec.get("id"))
                if len(self._internal_ids) > 1000:
                    self._internal_ids.clear()
                if not heart:
                    return
            resend = f"  (resend {rec['attempt']})" if rec.get("attempt", 1) > 1 else ""
            self._append_log(f"{stamp} → {rec.get('line', '')}{resend}")
        elif kind == "rx":
            if rec.get("type") == "reply" and rec.get("id") in self._internal_ids:
                self._internal_ids.discard(rec.get("id"))
                if not heart:
                    return
            colour = None
            if rec.get("type") == "event":
                colour = "#388bfd"
            elif rec.get("ok") is False:
                colour = "#f85149"
            self._append_log(f"{stamp} ← {rec.get('line', '')}", colour)
        elif kind == "rx-bad":
            self._append_log(f"{stamp} ⚠ noise: {rec.get('bytes', '')!r} ({rec.get('error')})",
                             "#d29922")
        elif kind == "state":
            self._append_log(f"{stamp} ■ {rec.get('state')}: {rec.get('detail', '')}", "#8b949e")

    def _append_log(self, text: str, colour: str | None = None) -> None:
        if colour:
            from html import escape

            self.log_view.appendHtml(f'<span style="color:{colour}">{escape(text)}</span>')
        else:
            from html import escape

            self.log_view.appendHtml(escape(text))

    def _on_tick(self) -> None:
        self._blink = not self._blink
        if self.status is not None and self.status.strobe_running:
            self._show_strobe()
        if self.take_started is not None:
            el = time.monotonic() - self.take_started
            self.take_clock.setText(f"● REC {int(el // 60):02d}:{el % 60:04.1f}")
            self.take_clock.setStyleSheet("font-family:monospace; font-size:14px; color:#f85149;"
                                          " font-weight:bold;")
        else:
            self.take_clock.setText("no take")
            self.take_clock.setStyleSheet("font-family:monospace; font-size:14px;")
