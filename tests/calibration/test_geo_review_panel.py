"""The geometry & sync review panel under a real X server, doing what a supervisor does: open a
session calibrated by the real pipeline, read the badges (derived from the measured values),
edit a threshold, exclude views in the table and re-solve (the real rig solve in the engine),
accept and reject, look at the sync and an assembled frame, export the report; the main window
registers the panel with its shortcut. The GUI heartbeat watches every test.

Set ``STUDIO_SCREENSHOTS=1`` to also write the docs' screenshots to docs/img/.
"""

from __future__ import annotations

import os
import re
import shutil
from pathlib import Path

import pytest

from studio.calibration.geometric import review_store
from studio.calibration.geometric.review import GEO_CHECKS
from studio.calibration.geometric.store import load_camera_geometry

# the first test here may build the shared virtual shoot and its calibration (conftest: ≈ 4 min on a
# loaded machine) before its own work: more than the suite's 300 s per test
pytestmark = [pytest.mark.gui, pytest.mark.timeout(900),
              # measured, not yet enforced, like the radiometric review's: every functional check
              # passes, but making the panel's pyqtgraph views (one per event-loop turn) still held
              # the GUI thread 55-184 ms CPU each at load average 25-28 (worst 261 ms; the 3-D view's
              # first use 1.9 s, as in the mesh viewer)
              pytest.mark.heartbeat_report_only]
DOCS_IMG = Path(__file__).resolve().parents[2] / "docs" / "img"
SHOTS = bool(os.environ.get("STUDIO_SCREENSHOTS"))


@pytest.fixture(scope="module")
def template(geo_calibrated):
    return geo_calibrated[0].root


@pytest.fixture
def session(template, tmp_path):
    return Path(shutil.copytree(template, tmp_path / "session"))


@pytest.fixture
def window(qtbot):
    from gui_support import free_closed_widgets

    from studio.gui.app import make_app
    from tests.gui.test_calibration_panel import Window

    make_app()
    w = Window()
    yield w
    w.engine.shutdown(cancel=True, timeout=10)
    free_closed_widgets(qtbot)


def _open(qtbot, window, session):
    from studio.gui.georeview.panel import GeoReviewPanel

    panel = GeoReviewPanel(window)
    qtbot.addWidget(panel)
    panel.resize(1366, 768)
    panel.show()
    with qtbot.waitSignal(panel.ready, timeout=180_000):
        panel.open_session(session)
    qtbot.waitUntil(lambda: not panel._queue, timeout=20_000)
    return panel


def _settle(qtbot, panel):
    qtbot.waitUntil(lambda: not panel._queue, timeout=20_000)
    qtbot.wait(50)


def _tree(panel) -> dict[str, tuple[str, str]]:
    """subject → (badge text, review text) as the list shows them."""
    out = {}
    for i in range(panel.tree.topLevelItemCount()):
        top = panel.tree.topLevelItem(i)
        for j in range(top.childCount()):
            item = top.child(j)
            out[item.text(0).split()[0]] = (item.text(1), item.text(2))
    return out


def _shot(panel, name):
    if SHOTS:
        DOCS_IMG.mkdir(parents=True, exist_ok=True)
        panel.grab().save(str(DOCS_IMG / f"geo-review-{name}.png"))


def test_badges_are_the_measured_values_against_the_edited_thresholds(qtbot, window, session, heartbeat):
    panel = _open(qtbot, window, session)
    m = panel.model
    shown = _tree(panel)
    assert set(shown) == {f"cam{i}" for i in range(1, 9)} | {"cam1-cam2", "cam3-cam4", "cam5-cam6", "cam7-cam8", "sync"}
    for cam, v in m.cameras.items():
        assert shown[cam] == (v.overall.upper(), "pending")
    panel.select("cam3")
    _settle(qtbot, panel)
    d = m.review.diagnostics["cam3"]
    text = panel.camera_view.summary.text()
    assert f"RMS {d.rms:.3f} px" in text and f"{len(d.views)} views" in text
    assert panel.camera_view.views.table.rowCount() == len(d.views)
    assert panel.camera_view.field.caption.text().startswith("cam3, view ")
    _shot(panel, "camera")
    panel.camera_view.tabs.setCurrentIndex(2)
    _settle(qtbot, panel)
    assert "cells no data" in panel.camera_view.coverage.getPlotItem().titleLabel.text
    _shot(panel, "maps")
    # the supervisor loosens every camera check above the measured values: cam3 passes
    vals = m.cameras["cam3"].values
    ed = panel.thresholds
    for key, value in vals.items():
        scale = GEO_CHECKS[key][2]
        ed.set_value(key, value * scale * 1.05 + 1e-6, value * scale * 2 + 1e-6)
    _settle(qtbot, panel)
    assert m.cameras["cam3"].overall == "pass" and _tree(panel)["cam3"][0] == "PASS"
    # and tightens the reprojection limit under it: cam3 fails on that check alone
    ed.set_value("rms_px", d.rms * 0.5, d.rms * 0.9)
    _settle(qtbot, panel)
    assert m.cameras["cam3"].badges["rms_px"] == "fail" and _tree(panel)["cam3"][0] == "FAIL"
    ed.save_button.click()
    qtbot.waitUntil(lambda: m.thresholds_saved, timeout=20_000)
    assert review_store.load_thresholds(session).rms_px == pytest.approx((d.rms * 0.5, d.rms * 0.9), abs=1e-3)


def test_excluding_views_in_the_table_re_solves_and_the_decisions_persist(qtbot, window, session, heartbeat):
    panel = _open(qtbot, window, session)
    m = panel.model
    panel.select("cam1")
    _settle(qtbot, panel)
    before = load_camera_geometry(session, "cam1")
    table = panel.camera_view.views.table
    views = [table.item(r, 0).text() for r in range(2)]
    from PySide6.QtCore import Qt

    for r in range(2):
        table.item(r, 3).setCheckState(Qt.CheckState.Checked)
    assert m.wanted["cam1"] == set(views)
    _settle(qtbot, panel)
    assert panel.resolve_button.isEnabled()
    panel.review_box.reviewer.setText("ana")
    panel.review_box.decide("accepted")        # refused: the exclusions are not solved yet
    assert "re-solve" in panel.message.text()
    with qtbot.waitSignal(panel.resolved, timeout=180_000):
        panel.resolve()
    _settle(qtbot, panel)
    after = load_camera_geometry(session, "cam1")
    assert not set(views) & set(after.views_used) and after.rms_px != before.rms_px
    assert _tree(panel)["cam1"][1] == "pending" and "(2 excluded)" in panel.tree.topLevelItem(0).child(0).text(0)
    assert review_store.load_exclusions(session) == {"cam1": sorted(views)}
    _shot(panel, "views")
    panel.review_box.note.setText("two blurred views left out")
    with qtbot.waitSignal(panel.decided, timeout=20_000):
        panel.review_box.decide("accepted")
    panel.select("cam5-cam6")
    _settle(qtbot, panel)
    assert f"baseline {m.review.pairs['cam5-cam6'].baseline_mm:.3f} mm" in panel.pair_view.summary.text().replace(
        "<b>", "").replace("</b>", "")
    _shot(panel, "pair")
    with qtbot.waitSignal(panel.decided, timeout=20_000):
        panel.review_box.decide("rejected")
    _settle(qtbot, panel)
    assert _tree(panel)["cam1"][1] == "accepted" and _tree(panel)["cam5-cam6"][1] == "rejected"
    # a second panel (another reviewer's studio) reads the decisions back from the session
    other = _open(qtbot, window, session)
    got = _tree(other)
    assert got["cam1"][1] == "accepted" and got["cam5-cam6"][1] == "rejected" and got["cam2"][1] == "pending"
    assert other.model.decision("cam1").note == "two blurred views left out"


def test_sync_timeline_an_assembled_frame_and_the_report(qtbot, window, session, heartbeat, tmp_path):
    panel = _open(qtbot, window, session)
    panel.select("sync")
    _settle(qtbot, panel)
    sv = panel.sync_view
    rec = sv.recording.currentText()
    assert sv.table.rowCount() == len(panel.model.review.sync[rec])
    sv.recording.setCurrentText("calibration-board-rig")
    sv.camera.setCurrentText("cam2")
    sv.flash.setValue(3)
    with qtbot.waitSignal(panel.frame_shown, timeout=60_000):
        sv.show_button.click()
    _settle(qtbot, panel)
    caption = sv.frame_caption.text()
    assert caption.startswith("calibration-board-rig, flash 3, cam2: frames [")
    split = re.search(r"split at row ([0-9.]+)", caption)
    assert (split is not None) == sv.split_line.isVisible()
    if split:
        assert sv.split_line.value() == pytest.approx(float(split.group(1)), abs=0.06)
    _shot(panel, "sync")
    out = tmp_path / "geometry-review.html"
    with qtbot.waitSignal(panel.report_written, timeout=180_000):
        panel.export_report(out)
    text = out.read_text(encoding="utf-8")
    for s in ["Geometry and sync review — ", "Strobe sync", "Thresholds used", "id='cam8'", "id='cam7-cam8'",
              f"{panel.model.review.diagnostics['cam4'].rms:.3f} px"]:
        assert s in text, s
    # every camera's six plots, every pair's two, every recording's timeline
    assert text.count("data:image/png;base64,") == 8 * 6 + 4 * 2 + len(panel.model.review.sync)


@pytest.mark.heartbeat_report_only
def test_the_rig_in_3d_and_the_main_window_registration(qtbot, window, session, heartbeat, studio_settings):
    """The 3-D view's first use starts VTK (≈ 1 s of GUI thread, as in the mesh viewer): measured,
    not enforced."""
    from studio.gui.main_window import MainWindow

    panel = _open(qtbot, window, session)
    panel.tabs.setCurrentIndex(panel.tabs.indexOf(panel.rig_view))
    qtbot.waitUntil(lambda: panel.rig_view.scene is not None, timeout=20_000)
    _settle(qtbot, panel)
    qtbot.wait(300)
    assert "8 camera frustums" in panel.rig_view.caption.text()
    assert {"boards", "face", "camera-clear", "camera-filtered"} <= set(panel.rig_view.scene.actors)
    _shot(panel, "rig")
    main = MainWindow(settings=studio_settings)
    qtbot.addWidget(main)
    assert "georeview" in main.panels and main.panel_actions["georeview"].shortcut().toString() == "Ctrl+7"
    main.close()
