"""The rig panel, for real: Qt widgets in the main window, driven by clicks and shortcuts, talking
to sim:// and to the real firmware in simavr; an unplug shows as a fault and recovers."""

from __future__ import annotations


import pytest
from PySide6.QtCore import Qt

from studio.rig import sim
from studio.rig.emulator import pulse_train, read_pinlog
from studio.rig.riglog import read_rig_log

pytestmark = pytest.mark.gui


@pytest.fixture
def panel(main_window, tmp_path):
    p = main_window.panels["rig"]
    p.log_dir = tmp_path / "rig-logs"
    return p


def connect(qtbot, panel, url):
    panel.port_combo.setCurrentText(url)
    qtbot.mouseClick(panel.connect_button, Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: panel.state == "ready", timeout=8000)


def test_lights_take_shortcuts_and_unplug_on_sim(qtbot, main_window, panel, sim_name):
    dev = sim.device(sim_name)
    assert not panel.start_take_button.isEnabled()  # nothing to drive yet
    assert panel.camera_tiles[1].state_label.text().startswith("? unknown")   # not "idle" before connecting
    assert panel.connection.badge.text() == "NOT CONNECTED"
    connect(qtbot, panel, f"sim://{sim_name}?latency_ms=150")
    assert panel.start_take_button.isEnabled() and "firmware 1.0.0-sim" in panel.detail_label.text()
    assert panel.connection.badge.text() == "SIMULATOR"           # nobody shoots on sim:// by mistake

    # the port answers 150 ms late: a click must not wait for it — the heartbeat of the
    # main_window fixture fails the test if the GUI thread waited in studio code (or ran > 50 ms);
    # the command itself goes out on the client's own thread
    qtbot.mouseClick(panel.light_buttons[3], Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: dev.snapshot()["lights"] == 0b100, timeout=3000)
    qtbot.waitUntil(lambda: panel.light_buttons[3].isChecked(), timeout=3000)
    qtbot.mouseClick(panel.all_on, Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: all(b.isChecked() for b in panel.light_buttons.values()), timeout=3000)

    # start a take with F5 (a window-wide shortcut), stop it with F6
    panel.take_name.setText("t042")
    panel.take_expression.setCurrentText("smile")
    main_window.activateWindow()
    qtbot.waitUntil(main_window.isActiveWindow, timeout=3000)  # window shortcuts need focus
    qtbot.keyClick(panel.take_name, Qt.Key.Key_F5)
    qtbot.waitUntil(lambda: dev.snapshot()["strobe"] and dev.snapshot()["rec"] == 0xFF, timeout=4000)
    qtbot.waitUntil(lambda: all(t.state_label.text().startswith("● REC")
                                for t in panel.camera_tiles.values()), timeout=3000)
    qtbot.waitUntil(lambda: "STROBING 59.940 Hz" in panel.strobe_label.text(), timeout=3000)
    qtbot.waitUntil(lambda: panel.take_clock.text().startswith("● REC"), timeout=3000)
    assert not panel.start_take_button.isEnabled()               # one take at a time
    assert "#da3633" in panel.takes.styleSheet()                  # the take box is framed red while recording
    qtbot.wait(300)
    qtbot.keyClick(panel.take_name, Qt.Key.Key_F6)
    qtbot.waitUntil(lambda: not dev.snapshot()["strobe"] and dev.snapshot()["rec"] == 0, timeout=4000)
    qtbot.waitUntil(lambda: panel.take_clock.text() == "no take", timeout=3000)

    # unplug: a fault, controls off, no stale state shown; plug back: recovers, state re-read
    dev.unplug()
    qtbot.waitUntil(lambda: panel.state == "fault", timeout=4000)
    assert panel.lamp.styleSheet().count("#f85149") and not panel.start_take_button.isEnabled()
    assert "unknown" in panel.strobe_label.text()
    assert not any(b.isChecked() for b in panel.light_buttons.values())
    dev.plug()  # a USB-powered board: it rebooted, all dark
    qtbot.waitUntil(lambda: panel.state == "ready", timeout=8000)
    qtbot.waitUntil(lambda: panel.status is not None, timeout=3000)
    assert panel.status.lights == 0 and not any(b.isChecked() for b in panel.light_buttons.values())
    assert panel.camera_tiles[1].state_label.text().startswith("idle")

    log_text = panel.log_view.toPlainText()
    assert "take t042 · smile start" in log_text and "fault" in log_text
    files = list(panel.log_dir.glob("rig-*.jsonl"))
    records = read_rig_log(files[0])
    takes = [r for r in records if r["kind"] == "take"]
    assert [t["action"] for t in takes] == ["start", "stop"] and takes[0]["name"] == "t042"
    assert takes[0]["expression"] == "smile" and takes[0]["strobe"]["freq_hz"] == 59.94 and takes[0]["lead_s"] == 0.4
    panel.grab().save(str(panel.log_dir / "rig-panel.png"))

    qtbot.mouseClick(panel.connect_button, Qt.MouseButton.LeftButton)  # disconnect: safe state
    assert panel.state == "disconnected" and panel.client is None
    qtbot.waitUntil(lambda: dev.snapshot()["lights"] == 0, timeout=3000)  # SAFE NOW was sent
    assert not dev.snapshot()["strobe"]


def test_errors_from_the_rig_are_shown_not_raised(qtbot, panel, sim_name):
    connect(qtbot, panel, f"sim://{sim_name}")
    panel.width_spin.setValue(9000)  # too long for 59.94 Hz (half period 8341 µs)
    qtbot.mouseClick(panel.strobe_start_button, Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: any("width_us = 9000" in e for e in panel.errors), timeout=2000)
    assert "width_us = 9000" in panel.log_view.toPlainText()
    assert not sim.device(sim_name).snapshot()["strobe"]


def test_take_on_the_real_firmware(qtbot, panel, run_firmware):
    emu = run_firmware(speed=1.0)
    connect(qtbot, panel, emu.port)
    assert "firmware 1.0.0 " in panel.detail_label.text()
    qtbot.mouseClick(panel.light_buttons[1], Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: panel.light_buttons[1].isChecked(), timeout=3000)
    qtbot.mouseClick(panel.start_take_button, Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: panel.status is not None and panel.status.recording == 0xFF
                    and panel.status.strobe_running, timeout=4000)
    qtbot.wait(400)
    qtbot.mouseClick(panel.stop_take_button, Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: panel.status.recording == 0 and not panel.status.strobe_running,
                    timeout=4000)
    qtbot.waitUntil(lambda: panel.runner.state.value == "idle", timeout=4000)   # the take is over
    client = panel.client
    qtbot.mouseClick(panel.connect_button, Qt.MouseButton.LeftButton)  # safe state on disconnect
    qtbot.waitUntil(lambda: client.state.value == "closed", timeout=3000)
    emu.stop()
    log = read_pinlog(emu.pinlog)
    flashes = pulse_train(log, "D9", max_width_s=0.003)
    assert len(flashes.rises) >= 15  # ~0.4 s at 59.94 Hz
    assert len([e for e in log if e.pin == "A0" and e.level == 1]) == 2  # camera 1: start, stop
    assert [e.level for e in log if e.pin == "D2"][-1] == 0  # disconnect → safe: panel 1 off


@pytest.mark.heartbeat_report_only   # 51-85 ms: a new session's panels and a connect at once (README, GUI heartbeat)
def test_takes_go_into_the_open_session_with_counting_names(qtbot, main_window, panel, sim_name, tmp_path):
    from PySide6.QtWidgets import QMessageBox

    from studio.session import load_manifest

    assert main_window.new_session(tmp_path / "shoot", "monday shoot")
    assert panel.take_name.text() == "take-001"
    connect(qtbot, panel, f"sim://{sim_name}")
    for expected in ("take-001", "take-002"):
        panel.take_expression.setCurrentText("smile")
        qtbot.mouseClick(panel.start_take_button, Qt.MouseButton.LeftButton)
        qtbot.waitUntil(lambda: panel.runner.state.value == "recording", timeout=5000)
        qtbot.mouseClick(panel.stop_take_button, Qt.MouseButton.LeftButton)
        qtbot.waitUntil(lambda: panel.runner.state.value == "idle", timeout=5000)
        qtbot.waitUntil(lambda e=expected: panel.take_name.text() != e, timeout=3000)
    # the take records reach the manifest through the engine (its writer): wait for the second's
    # stop to be written, however busy the machine (not a wall-clock limit: a hang guard)
    qtbot.waitUntil(lambda: [t.stop is not None for t in load_manifest(tmp_path / "shoot")[0].takes] == [True, True],
                    timeout=20000)
    m = load_manifest(tmp_path / "shoot")[0]
    assert [t.name for t in m.takes] == ["take-001", "take-002"] and panel.take_name.text() == "take-003"
    assert all(t.stop > t.start for t in m.takes) and m.rig_log == "rig-log.jsonl"
    takes = [r for r in read_rig_log(tmp_path / "shoot" / "rig-log.jsonl") if r["kind"] == "take"]
    assert [(r["name"], r["action"]) for r in takes] == [("take-001", "start"), ("take-001", "stop"),
                                                         ("take-002", "start"), ("take-002", "stop")]
    assert panel.takes.list.count() == 2 and "take-002" in panel.takes.list.item(0).text()

    # disconnecting mid-take asks first; Cancel keeps the take running
    qtbot.mouseClick(panel.start_take_button, Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: panel.runner.state.value == "recording", timeout=5000)
    qtbot.mouseClick(panel.connect_button, Qt.MouseButton.LeftButton)
    box = panel._confirm
    assert box is not None and box.isVisible() and panel.client is not None
    box.button(QMessageBox.StandardButton.Cancel).click()
    assert panel.client is not None and panel.runner.state.value == "recording"
    assert main_window.busy_reasons()                               # closing the window would ask too
    qtbot.mouseClick(panel.connect_button, Qt.MouseButton.LeftButton)
    panel._confirm.button(QMessageBox.StandardButton.Yes).click()
    assert panel.client is None
    qtbot.waitUntil(lambda: not sim.device(sim_name).snapshot()["strobe"], timeout=3000)   # safe state
