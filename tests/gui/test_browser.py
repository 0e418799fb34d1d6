"""The session browser on a real rendered session: recordings, the frame viewer (scrub, play, the
row profile), the step states from the manifest, and a pair's calibrated frame into the inspector."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from gui_support import open_session

pytestmark = pytest.mark.gui


@pytest.fixture(scope="module")
def calibrated(tiny_shoot, tmp_path_factory):
    """A copy of the tiny shoot (tests/conftest.py) with its anger take synced and pair 1
    calibrated and accepted (the supervisor's step)."""
    import shutil

    from studio.calibration import store
    from studio.calibration.pipeline import calibrate_session
    from studio.session import Session
    from studio.sync import sync_session

    out = tmp_path_factory.mktemp("browse")
    shutil.copytree(tiny_shoot / "session", out / "session")
    root = out / "session"
    sync_session(None, Session.open(root), ["anger"])   # its pair frames are then one instant
    calibrate_session(None, root, ["cam1", "cam2"])
    for cam in ("cam1", "cam2"):
        store.set_review(root, cam, "accepted", "sam")
    return root


def test_browse_scrub_play_and_step_states(calibrated, main_window, qtbot):
    browser = main_window.panels["browser"]
    assert open_session(main_window, qtbot, calibrated.parent)      # the synth folder: its session is found
    main_window.show_panel("browser")
    takes = browser.tree.topLevelItem(0)
    assert takes.text(0) == "Takes" and takes.childCount() >= 2
    browser.select_video("anger", "cam3")
    viewer = browser.viewer
    qtbot.waitUntil(lambda: viewer.profile is not None and "anger · cam3" in viewer.caption.text(), timeout=10000)
    assert viewer.caption.text().count("dark") == 1                           # frame 1 is in the dark lead-in
    viewer.seek(viewer.frames // 2)
    qtbot.waitUntil(lambda: f"frame {viewer.frames // 2 + 1}/" in viewer.caption.text(), timeout=10000)
    assert viewer.profile.mean() > 8 and len(viewer.profile) == 240
    viewer.play_button.setChecked(True)
    start = viewer.index
    qtbot.waitUntil(lambda: viewer.index >= start + 3, timeout=10000)
    viewer.play_button.setChecked(False)

    states = {(r.step, r.subject): r.state for r in browser.step_rows}
    assert states[("calibrate radiometric", "cam1")] == "done" and states[("review radiometric", "cam1")] == "done"
    assert states[("calibrate radiometric", "cam5")] == "missing" and states[("footage", "anger")] == "done"
    assert browser.steps.rowCount() == len(browser.step_rows)


@pytest.mark.heartbeat_report_only   # it shows an inversion in the inspector: see tests/gui/test_inspector.py
def test_a_pairs_maps_without_picking_files(calibrated, main_window, qtbot):
    assert open_session(main_window, qtbot, calibrated)
    browser, inspector = main_window.panels["browser"], main_window.panels["inspector"]
    with qtbot.waitSignal(inspector.texture_loaded, timeout=60000):
        browser.open_pair_maps(1, "anger")
    assert "calibrated" in inspector.model.name and inspector.pixels.shape == (240, 320, 6)
    assert "pair 1" in inspector.source_label.text() and "flash" in inspector.source_label.text()
    with qtbot.waitSignal(inspector.result_ready, timeout=120000):
        inspector.run("six")
    hb = inspector.result.maps.hemoglobin
    face = np.isfinite(hb)
    assert face.mean() > 0.2                                       # most of the view inverts
    assert 0.001 < np.nanmedian(hb) < 0.05                         # a plausible blood fraction


def test_pair_maps_need_accepted_calibrations(calibrated, main_window, qtbot):
    assert open_session(main_window, qtbot, calibrated)
    inspector = main_window.panels["inspector"]
    with qtbot.waitSignal(inspector.step_failed, timeout=60000) as blocker:
        main_window.panels["browser"].open_pair_maps(2, "anger")
    assert "no radiometric calibration" in blocker.args[0] or "not accepted" in blocker.args[0]
