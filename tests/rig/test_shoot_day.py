"""A shoot day in one studio, for real: open a session, record two takes on the real firmware in
simavr, review a calibration, open a pair's maps — one main window, every panel on the open session.

With ``STUDIO_SCREENSHOTS=1`` the window is saved at each step into docs/img/shoot-day-*.png (the
README's pictures come from this test).
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import numpy as np
import pytest
from PySide6.QtCore import Qt

from gui_support import open_session
from studio.rig.riglog import read_rig_log
from studio.session import load_manifest

# it drives the calibration review panel, whose plot drawing is measured but not yet enforced
pytestmark = [pytest.mark.gui, pytest.mark.heartbeat_report_only]
DOCS_IMG = Path(__file__).resolve().parents[2] / "docs" / "img"


def _shot(window, name: str, tmp_path: Path, qtbot=None) -> None:
    if qtbot is not None:
        qtbot.wait(300)   # the deferred views drawn
    path = tmp_path / name
    window.grab().save(str(path))
    assert path.stat().st_size > 10_000
    if os.environ.get("STUDIO_SCREENSHOTS"):
        DOCS_IMG.mkdir(parents=True, exist_ok=True)
        shutil.copy(path, DOCS_IMG / name)


@pytest.fixture
def shoot(tiny_shoot, tmp_path):
    """A copy of the tiny shoot (tests/conftest.py) whose pair 1 was calibrated (cameras 1 and 2)
    but not yet reviewed."""
    from studio.calibration.pipeline import calibrate_session

    root = tmp_path / "shoot" / "session"
    shutil.copytree(tiny_shoot / "session", root)
    calibrate_session(None, root, ["cam1", "cam2"])
    return root


def test_a_shoot_day(shoot, run_firmware, main_window, qtbot, tmp_path):
    w = main_window
    w.resize(1366, 768)
    # 1. open the session: every panel follows
    assert open_session(w, qtbot, shoot.parent)
    w.show_panel("browser")
    browser = w.panels["browser"]
    browser.select_video("anger", "cam1")
    viewer = browser.viewer
    qtbot.waitUntil(lambda: viewer.profile is not None, timeout=10000)
    viewer.seek(viewer.frames // 2)
    qtbot.waitUntil(lambda: f"frame {viewer.frames // 2 + 1}/" in viewer.caption.text(), timeout=10000)
    _shot(w, "shoot-day-1-session.png", tmp_path)

    # 2. two takes on the emulator (the real firmware), into the open session
    emu = run_firmware(speed=1.0)
    rig = w.panels["rig"]
    w.show_panel("rig")
    rig.port_combo.setCurrentText(emu.port)
    rig.connection.emulator_links.add(emu.port)
    qtbot.mouseClick(rig.connect_button, Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: rig.state == "ready", timeout=10000)
    assert rig.connection.badge.text() == "EMULATOR"
    for expression in ("smile", "anger"):
        rig.take_expression.setCurrentText(expression)
        qtbot.waitUntil(rig.start_take_button.isEnabled, timeout=10000)
        qtbot.mouseClick(rig.start_take_button, Qt.MouseButton.LeftButton)
        try:
            qtbot.waitUntil(lambda: rig.runner.state.value in ("recording", "failed"), timeout=10000)
        except Exception:
            raise AssertionError(f"{rig.runner.state.value} {rig.errors} {rig.state}")
        assert rig.runner.state.value == "recording", rig.errors
        qtbot.wait(700)
        if expression == "anger":
            _shot(w, "shoot-day-2-recording.png", tmp_path)
        qtbot.mouseClick(rig.stop_take_button, Qt.MouseButton.LeftButton)
        qtbot.waitUntil(lambda: rig.runner.state.value == "idle", timeout=10000)
    try:
        qtbot.waitUntil(lambda: rig.takes.list.count() == 4, timeout=20000)   # a hang guard: the take is written by the engine
    except Exception:
        raise AssertionError(f"{rig.takes.list.count()} {rig.errors} {[t.name for t in w.studio.session.manifest.takes]}")
    m = load_manifest(shoot, check_files=False)[0]
    assert [t.name for t in m.takes][-2:] == ["take-001", "take-002"]
    takes = [r for r in read_rig_log(shoot / m.rig_log) if r["kind"] == "take"]
    assert [(r["name"], r["action"]) for r in takes][-4:] == [("take-001", "start"), ("take-001", "stop"),
                                                              ("take-002", "start"), ("take-002", "stop")]
    _shot(w, "shoot-day-3-takes.png", tmp_path)

    # 3. review the calibration of pair 1
    cal = w.panels["calibration"]
    w.show_panel("calibration")
    qtbot.waitUntil(lambda: "cam1" in cal.cals and "cam2" in cal.cals, timeout=20000)
    for cam in ("cam1", "cam2"):
        with qtbot.waitSignal(cal.views_drawn, timeout=10000):
            cal.select_camera(cam)
        with qtbot.waitSignal(cal.review_saved, timeout=10000):
            cal.review("accepted", "sam", "shoot day: chart lit evenly")
    _shot(w, "shoot-day-4-review.png", tmp_path, qtbot)

    # 4. the pair's maps, from the browser, without picking files
    inspector = w.panels["inspector"]
    with qtbot.waitSignal(inspector.texture_loaded, timeout=60000):
        browser.open_pair_maps(1, "anger")
    with qtbot.waitSignal(inspector.result_ready, timeout=120000):
        inspector.run("six")
    inspector.show_map("hemoglobin")
    assert np.isfinite(inspector.result.maps.hemoglobin).mean() > 0.2
    inspector.view.auto.setChecked(False)        # the face's range (the registration's edges fit badly)
    inspector.view.lo.setValue(0.0)
    inspector.view.hi.setValue(3.0)
    inspector.probe(120, 160)
    _shot(w, "shoot-day-5-maps.png", tmp_path, qtbot)
    w.show_panel("browser")
    qtbot.waitUntil(lambda: {(r.step, r.subject): r.state for r in browser.step_rows}
                    .get(("review radiometric", "cam1")) == "done", timeout=10000)
    states = {(r.step, r.subject): r.state for r in browser.step_rows}
    assert states[("review radiometric", "cam1")] == "done" and states[("footage", "take-001")] == "missing"

    qtbot.mouseClick(rig.connect_button, Qt.MouseButton.LeftButton)   # end of the day: safe state
    assert rig.client is None
