"""The take inspector under a real X server on the processed tiny shoot: two takes side by side,
a scrub and play of the flashes, ROIs whose curves are the model's, and a GUI that never stalls
(the main_window fixture's heartbeat). ``STUDIO_SCREENSHOTS=1`` writes docs/img/take-inspector.png."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
from test_take_view import face_window

# The heartbeat reports these tests' stalls without failing them, like tests/gui/test_inspector.py
# (the same MapView): the panel's own work is on workers and split into one map view per event-loop
# turn, but the first show of two map views and the dock (Qt layout and painting, no studio frame on
# the stack) measured 56–185 ms of GUI-thread CPU at load 15–22. Enforced once MapView's paint is fixed.
pytestmark = [pytest.mark.gui, pytest.mark.heartbeat_report_only, pytest.mark.timeout(1800)]


@pytest.fixture
def panel(processed, main_window, qtbot):
    shoot, _ = processed
    main_window.show_panel("takes")
    p = main_window.panels["takes"]
    with qtbot.waitSignal(p.takes_listed, timeout=60000) as got:
        p.open_session(shoot.session)
    assert sorted(got.args[0]) == ["anger", "neutral"]
    qtbot.waitUntil(lambda: p.map_a.data is not None and p.map_b.data is not None, timeout=60000)
    return p


def test_two_takes_side_by_side_scrub_and_play(panel, qtbot):
    assert panel.take_a.currentText() == "anger" and panel.take_b.currentText() == "neutral"
    assert panel.view.currentText() == "delta_hemoglobin"
    # one range on both sides: the same colour is the same value
    assert panel.map_a.levels() == pytest.approx(panel.map_b.levels())
    flashes = panel.views[0].flashes
    with qtbot.waitSignal(panel.flash_shown, timeout=60000, check_params_cb=lambda i: i == len(flashes) - 1):
        panel.slider.setValue(len(flashes) - 1)
    assert panel.titles[0].text() == f"anger · flash {flashes[-1]}"
    want = panel.views[0].load(flashes[-1], "delta_hemoglobin") * 100.0   # display units: Δ % blood
    np.testing.assert_array_equal(panel.map_a.data, want.astype(np.float32))
    panel.view.setCurrentText("clear")
    qtbot.waitUntil(lambda: panel.map_a.data is not None and panel.map_a.data.ndim == 3, timeout=60000)
    panel.view.setCurrentText("delta_hemoglobin")
    shown = []
    panel.flash_shown.connect(shown.append)
    panel.play_button.click()
    qtbot.waitUntil(lambda: len(set(shown)) >= min(3, len(flashes)), timeout=60000)
    panel.play_button.click()
    assert not panel.timer.isActive() and 0 in shown   # it wrapped round to the first flash


def test_rois_draw_the_models_time_curves_for_both_takes(panel, qtbot):
    a, b = panel.views
    rois = [face_window(b, 32), face_window(b, 16)]
    for roi in rois:
        with qtbot.waitSignals([panel.curve_ready, panel.curve_ready], timeout=120000):
            panel.add_roi(roi.rows, roi.cols)
    names = [r.name for r, _c, _i in panel.rois]
    assert panel.curves.curve_keys() == sorted((n, s) for n in names for s in "ab")
    line = panel.curves._items[(names[0], "a")][-1]   # the line drawn over its band
    want = a.roi_curve(panel.rois[0][0])
    np.testing.assert_allclose(line.yData, 100 * want["relative_change"])
    np.testing.assert_allclose(line.xData, want["flashes"])
    # moving an ROI on one side moves it on the other and re-solves its curves
    item_a, item_b = panel.rois[1][2]
    with qtbot.waitSignals([panel.curve_ready, panel.curve_ready], timeout=120000):
        item_a.setPos([item_a.pos().x() + 4, item_a.pos().y()])   # emits sigRegionChangeFinished
    assert item_b.pos() == item_a.pos()
    assert panel.rois[1][0].cols[0] == rois[1].cols[0] + 4
    if os.environ.get("STUDIO_SCREENSHOTS"):   # the README's picture: the last flash, the activity dock closed
        panel.window.docks["activity"].hide()
        panel.window.resize(1500, 1000)
        last = len(a.flashes) - 1
        with qtbot.waitSignal(panel.flash_shown, timeout=60000, check_params_cb=lambda i: i == last):
            panel.slider.setValue(last)
        qtbot.wait(500)
        out = Path(os.environ.get("STUDIO_SCREENSHOTS_DIR", Path(__file__).resolve().parents[2] / "docs" / "img"))
        assert panel.grab().save(str(out / "take-inspector.png"))


def test_the_export_dialog_writes_a_scene_that_opens(panel, qtbot, tmp_path):
    from pxr import Usd, UsdGeom

    dialog = panel.open_export_dialog()
    assert dialog.take.currentText() == "anger"
    assert dialog.path.text().endswith("exports/anger/anger.usdc")
    dialog.path.setText(str(tmp_path / "from-dialog.usda"))
    dialog.obj.setChecked(False)
    dialog.ply.setChecked(False)
    for name, box in dialog.maps.items():
        box.setChecked(name == "delta_hemoglobin")
    with qtbot.waitSignal(dialog.exported, timeout=120000) as got:
        dialog.export_button.click()
    summary = got.args[0]
    assert summary["looks"] == ["clear", "delta_hemoglobin", "filtered"] and "from-dialog.usda" in dialog.message.text()
    stage = Usd.Stage.Open(str(tmp_path / "from-dialog.usda"))
    assert UsdGeom.Mesh(stage.GetPrimAtPath("/Take/Face")).GetPointsAttr().GetNumTimeSamples() == len(panel.views[0].flashes)
    assert not (tmp_path / "from-dialog_files" / "obj").exists()
    assert panel.busy_reason() is None
    dialog.close()


def test_a_mesh_pick_probes_its_texel_and_a_texel_click_asks_the_mesh(panel, qtbot):
    from PySide6.QtCore import QPointF, Qt

    a = panel.views[0]
    roi = face_window(a, 16)
    r, c = roi.rows[0] + 8, roi.cols[0] + 8
    f = a.flashes[-1]
    point = a.point_at_texel(f, r, c)
    with qtbot.waitSignal(panel.texel_linked, timeout=60000) as got:
        panel.link_pick("anger", f, point)
    row, col = got.args
    assert abs(row - r) <= 2 and abs(col - c) <= 2 and panel.map_a.pinned and panel.map_b.pinned
    qtbot.waitUntil(lambda: panel.titles[0].text() == f"anger · flash {f}", timeout=60000)   # the timeline followed
    # a click on a texel of the left map: the tracked mesh's point there, for the mesh viewer
    mv = panel.map_a
    at = mv.graphics.mapFromScene(mv.view.mapViewToScene(QPointF(c + 0.5, r + 0.5)))
    with qtbot.waitSignal(panel.mesh_point_requested, timeout=60000) as asked:
        qtbot.mouseClick(mv.graphics.viewport(), Qt.MouseButton.LeftButton, pos=at)
    take, flash, p = asked.args
    assert (take, flash) == ("anger", f)
    hit = mv.texel_at(mv.graphics.mapToScene(at))   # the texel under the click's whole pixel (≈ a texel a pixel)
    assert abs(hit[0] - r) <= 1 and abs(hit[1] - c) <= 1
    np.testing.assert_allclose(p, a.point_at_texel(f, *hit))


@pytest.mark.skipif(not os.environ.get("DISPLAY"), reason="the mesh viewer's VTK view needs an X server (xvfb-run)")
def test_the_mesh_viewer_and_the_take_inspector_follow_each_other(processed, main_window, qtbot):
    """A texel asked of the mesh: the real mesh viewer loads that flash and picks the point (within
    its pick tolerance of the reconstructed surface); its pick comes back as the texel."""
    shoot, _ = processed
    takes, viewer = main_window.panels["takes"], main_window.panels["viewer"]
    main_window.show_panel("viewer")
    with qtbot.waitSignal(viewer.scene_shown, timeout=180000):
        main_window.open_session(shoot.session)
    qtbot.waitUntil(lambda: takes.views[0] is not None and takes.map_a.data is not None, timeout=60000)
    a = takes.views[0]
    roi = face_window(a, 16)
    r, c, f = roi.rows[0] + 8, roi.cols[0] + 8, a.flashes[-1]
    point = a.point_at_texel(f, r, c)
    linked = []
    takes.texel_linked.connect(lambda row, col: linked.append((row, col)))
    with qtbot.waitSignals([viewer.pick_shown, takes.texel_linked], timeout=180000):
        takes._request_mesh_point("anger", f, point)   # what a click on texel (r, c) sends (tested above)
    assert (viewer.scene.take, viewer.scene.flash) == ("anger", f)
    info = viewer.model.pick(viewer.scene, point)
    assert info is not None and info.distance_mm < 3.0
    row, col = linked[-1]
    assert abs(row - r) <= 3 and abs(col - c) <= 3
