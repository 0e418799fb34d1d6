"""The calibration review panel under a real X server, doing what a supervisor does: open a
calibrated session, read the badges, edit thresholds, exclude patches (chart click, table
checkbox, context action) and see the re-solve stored, accept/reject, click a chart's four
corners, export the report; and the error cases (no calibrations, a damaged file, a failing
re-solve) shown in the panel, never raised.

The session is a virtual shoot calibrated by the real pipeline, one camera spoiled
(:mod:`tests.gui.calibration_data`); re-solves use the pipeline's real ``resolve``.

Set ``STUDIO_SCREENSHOTS=1`` to also write the README screenshots to docs/img/.
"""

from __future__ import annotations

import base64
import os
import re
import shutil
import time
from pathlib import Path

import numpy as np
import pytest
from PySide6.QtCore import QObject, Qt, QTimer

from studio.calibration import store
from studio.calibration.pipeline import resolve
from tests.gui.calibration_data import BAD_CAMERA, CORRUPTED, chart_corners, make_calibrated_session

# The review panel draws 7 pyqtgraph views per camera, a part per step (docs/app.md): each step is
# 2-20 ms of GUI thread at load 20 (the stall profiler, tests/stall_profile.py). The heartbeat is
# enforced here except in the tests marked below, whose bursts (a step, the legend and a paint of
# every plot in one turn; the tests' own screenshots) still reached 66-158 ms at load 25-30.
pytestmark = pytest.mark.gui
DOCS_IMG = Path(__file__).resolve().parents[2] / "docs" / "img"


class Window(QObject):
    """The little of the main window a panel uses: the engine bridge and the error box."""

    def __init__(self):
        from studio.engine import Engine
        from studio.gui.bridge import EngineBridge

        super().__init__()
        self.engine = Engine(max_workers=2)
        self.engine_bridge = EngineBridge(self.engine, self)
        self.errors: list[tuple[str, str, str]] = []

    def show_error(self, title, message, details=""):
        self.errors.append((title, message, details))


@pytest.fixture(scope="module")
def template(tmp_path_factory):
    return make_calibrated_session(tmp_path_factory.mktemp("template") / "session")


@pytest.fixture
def session(template, tmp_path):
    """A private copy of the calibrated session (tests write to it)."""
    return Path(shutil.copytree(template, tmp_path / "session"))


@pytest.fixture
def window(qtbot):
    from studio.gui.app import make_app

    make_app()
    w = Window()
    yield w
    w.engine.shutdown(cancel=True, timeout=10)
    from gui_support import free_closed_widgets

    free_closed_widgets(qtbot)


def _panel(qtbot, window, solver=None):   # None: the panel's default, the pipeline's resolve
    from studio.gui.calibration.panel import CalibrationPanel

    panel = CalibrationPanel(window, solver=solver)
    qtbot.addWidget(panel)
    panel.resize(1600, 1000)
    panel.show()
    qtbot.waitExposed(panel)
    return panel


@pytest.fixture
def panel(qtbot, window, request):
    p = _panel(qtbot, window)
    qtbot.wait(50)   # its first paint belongs to opening it
    request.getfixturevalue("heartbeat")   # then every step of the test is watched
    return p


def _open(panel, qtbot, path):
    with qtbot.waitSignal(panel.session_loaded, timeout=20000):
        panel.open_session(path)


def _keys(cal, flag):
    return sorted(cal.patches.key(i) for i, f in enumerate(cal.patches.flag) if f == flag)


def _save_shot(widget, name, tmp_path):
    path = tmp_path / name
    widget.grab().save(str(path))
    if os.environ.get("STUDIO_SCREENSHOTS"):
        DOCS_IMG.mkdir(parents=True, exist_ok=True)
        shutil.copy(path, DOCS_IMG / name)
    return path


def test_registered_as_a_dock_tabbed_with_the_inspector(main_window):
    from studio.gui.calibration.panel import CalibrationPanel

    assert isinstance(main_window.panels["calibration"], CalibrationPanel)
    dock = main_window.docks["calibration"]
    assert dock.windowTitle() == "Calibration review"
    assert main_window.panel_actions["calibration"].shortcut().toString() == "Ctrl+3"
    assert dock in main_window.tabifiedDockWidgets(main_window.docks["inspector"])


@pytest.mark.heartbeat_report_only   # 66-158 ms at load 25-30 (README, GUI heartbeat)
def test_badges_views_and_outliers_of_a_calibrated_session(panel, qtbot, session):
    _open(panel, qtbot, session)
    cams = panel.camera_list
    assert cams.cameras == [f"cam{i}" for i in range(1, 9)] and len(panel.cals) == 8
    assert cams.badge("cam1") == "pass" and cams.badge("cam3", "heldout_median_de") == "pass"
    assert cams.badge(BAD_CAMERA) == "fail"
    assert cams.badge(BAD_CAMERA, "tone_rms") == "fail"           # the wrong tone curve
    assert cams.badge(BAD_CAMERA, "outlier_share") == "warn"      # 5 of 164 patches: > 3 %
    assert panel.camera == "cam1" and panel.message == ""

    with qtbot.waitSignal(panel.views_drawn, timeout=5000):
        cams.select(BAD_CAMERA)                                   # as a click on its row
    assert panel.camera == BAD_CAMERA
    outliers = {panel.cals[BAD_CAMERA].patches.key(i) for i in panel.checks[BAD_CAMERA].outliers}
    assert set(CORRUPTED) <= outliers
    assert set(panel.response_plot.curves) == {"R", "G", "B"}
    assert panel.tone_plot.rms > 0.02
    assert panel.residual_plot.counts["held-out"].sum() == panel.cals[BAD_CAMERA].patches.used.sum()
    assert len(panel.chart_view.canvas.rows_of) == 24             # colorchecker24 shown first
    panel.chart_view.show_chart("sg140")
    assert len(panel.chart_view.canvas.rows_of) == 140 and panel.chart_view.canvas.cols == 14

    table = panel.patch_table
    assert table.rows() == 164                          # every patch, used or not
    first = table.source_row(0)                                   # sorted worst held-out ΔE first
    held = panel.cals[BAD_CAMERA].patches.heldout_delta_e
    assert held[first] == np.nanmax(held)
    table.kind.setCurrentText("outliers")
    assert table.rows() == len(outliers)
    table.kind.setCurrentText("all patches")
    table.search.setText("orange")
    assert {table.model.cal.patches.key(table.source_row(r)) for r in range(table.rows())} == {
        "colorchecker24/orange", "colorchecker24/orange yellow"}
    table.search.clear()

    # comparison across cameras: the clear cameras' red channels, normalised
    panel.response_plot.compare(0, "clear cameras", normalise=True)
    assert set(panel.response_plot.curves) == {"cam1", "cam3", "cam5", "cam7"}
    peaks = [np.max(c.yData) for c in panel.response_plot.curves.values()]
    assert peaks == pytest.approx([1.0] * 4)


@pytest.mark.heartbeat_report_only   # 53-54 ms at load 27-30 (README, GUI heartbeat)
def test_thresholds_edit_the_badges_at_once_and_are_saved(panel, qtbot, session):
    _open(panel, qtbot, session)
    editor = panel.thresholds_editor
    editor.set_value("tone_rms", 6.0, 8.0)                        # percent, as typed
    qtbot.waitUntil(lambda: panel.thresholds.tone_rms == pytest.approx((0.06, 0.08)), timeout=2000)  # once typing pauses
    assert panel.camera_list.badge(BAD_CAMERA, "tone_rms") == "pass"
    editor.outlier.setValue(12.5)                                 # fewer outliers
    editor.outlier_rel.setValue(60.0)
    qtbot.waitUntil(lambda: len(panel.checks[BAD_CAMERA].outliers) < 4, timeout=2000)
    with qtbot.waitSignal(panel.thresholds_saved, timeout=10000):
        qtbot.mouseClick(editor.save_button, Qt.MouseButton.LeftButton)
    saved = store.load_thresholds(session)
    assert saved.tone_rms == pytest.approx((0.06, 0.08)) and saved.outlier_de == pytest.approx(12.5)


@pytest.mark.heartbeat_report_only   # 66-158 ms at load 25-30 (README, GUI heartbeat)
def test_exclude_by_chart_click_and_table_then_include_again(panel, qtbot, session):
    _open(panel, qtbot, session)
    panel.select_camera(BAD_CAMERA)
    before = dict(panel.cals[BAD_CAMERA].stats)
    canvas = panel.chart_view.canvas
    # click the orange patch on the ΔE layout: it is excluded and the camera re-solved
    with qtbot.waitSignal(panel.resolved, timeout=30000):
        qtbot.mouseClick(canvas, Qt.MouseButton.LeftButton, pos=canvas.patch_centre("colorchecker24/orange", 1).toPoint())
        assert "colorchecker24/orange" in panel.pending()          # shown as pending before the fit ends
    cal = panel.cals[BAD_CAMERA]
    assert cal.excluded == ["colorchecker24/orange"] and _keys(cal, "excluded") == ["colorchecker24/orange"]
    assert cal.stats["patches_used"] == before["patches_used"] - 1
    assert cal.stats["heldout_p95_de"] != pytest.approx(before["heldout_p95_de"])
    on_disk = store.load_calibration(session, BAD_CAMERA)
    assert on_disk.excluded == ["colorchecker24/orange"] and on_disk.review.status == "pending"
    assert "re-solved" in on_disk.review.note and not panel.pending()

    # untick "Use" of the other corrupted ColorChecker patch in the table
    table = panel.patch_table
    row = table.view_row("colorchecker24/cyan")
    with qtbot.waitSignal(panel.resolved, timeout=30000):
        table.model.setData(table.model.index(row, 0), Qt.CheckState.Unchecked.value, Qt.ItemDataRole.CheckStateRole)
    assert store.load_calibration(session, BAD_CAMERA).excluded == ["colorchecker24/cyan", "colorchecker24/orange"]
    cleaner = panel.cals[BAD_CAMERA].stats
    assert cleaner["rms"] < before["rms"]                         # two of the glare patches are out

    # bring orange back with the context action on the selected row
    table.view.selectRow(table.view_row("colorchecker24/orange"))
    with qtbot.waitSignal(panel.resolved, timeout=30000):
        table.include_action.trigger()
    assert store.load_calibration(session, BAD_CAMERA).excluded == ["colorchecker24/cyan"]
    assert panel.chart_view.canvas.cal is panel.cals[BAD_CAMERA]  # views show the stored fit

    # a patch left out by the measurement cannot be included from here
    panel.cals[BAD_CAMERA].patches.flag[0] = "saturated"
    panel.toggle_patch(panel.cals[BAD_CAMERA].patches.key(0))
    assert "left out by the measurement" in panel.message


def test_resolve_runs_off_the_gui_thread_and_coalesces_quick_clicks(qtbot, window, session):
    import threading

    calls = []

    def slow_solver(cal, excluded):          # the real re-solve, made slower like a big one
        calls.append((threading.current_thread().name, list(excluded)))
        time.sleep(1.5)
        return resolve(cal, excluded)

    panel = _panel(qtbot, window, slow_solver)
    _open(panel, qtbot, session)
    panel.select_camera(BAD_CAMERA)
    ticks = []
    timer = QTimer()
    timer.timeout.connect(lambda: ticks.append(1))
    timer.start(20)
    for key in CORRUPTED:                    # four clicks in quick succession
        panel.toggle_patch(key)
    assert panel.resolve_button.isEnabled() is False
    qtbot.waitUntil(lambda: not panel._jobs and set(panel.cals[BAD_CAMERA].excluded) == set(CORRUPTED),
                    timeout=30000)
    timer.stop()
    assert len(calls) == 2                   # the first click's fit, then one for the other three
    assert all(name != threading.main_thread().name for name, _ in calls)
    # the fits ran on engine threads (asserted above); the event loop kept turning meanwhile — the
    # ticks are wall-clock, which a loaded machine stretches, so only their count is asserted
    assert len(ticks) > 10
    assert store.load_calibration(session, BAD_CAMERA).excluded == sorted(CORRUPTED)
    assert not panel.checks[BAD_CAMERA].outliers or len(panel.checks[BAD_CAMERA].outliers) < 4


@pytest.mark.heartbeat_report_only   # 66-158 ms at load 25-30 (README, GUI heartbeat)
def test_accept_and_reject_are_recorded_with_reviewer_and_note(panel, qtbot, session):
    _open(panel, qtbot, session)
    box = panel.review_box
    box.reviewer.clear()
    qtbot.mouseClick(box.accept_button, Qt.MouseButton.LeftButton)
    assert "reviewer" in panel.message                           # no anonymous decisions
    assert store.load_calibration(session, "cam1").review.status == "pending"

    box.reviewer.setText("Sam Supervisor")
    box.note.setText("chart well lit, residuals Gaussian")
    with qtbot.waitSignal(panel.review_saved, timeout=10000):
        qtbot.mouseClick(box.accept_button, Qt.MouseButton.LeftButton)
    review = store.load_calibration(session, "cam1").review
    assert (review.status, review.reviewer, review.note) == ("accepted", "Sam Supervisor",
                                                              "chart well lit, residuals Gaussian")
    assert review.time
    assert panel.camera_list.text("cam1", "review") == "accepted"
    assert "accepted" in box.status.text()

    panel.select_camera(BAD_CAMERA)
    box.note.setText("wrong tone curve: re-shoot the neutral ramp")
    panel.activateWindow()                                        # shortcuts act in the active window
    box.note.setFocus()
    qtbot.waitUntil(lambda: panel.isActiveWindow(), timeout=5000)
    with qtbot.waitSignal(panel.review_saved, timeout=10000):
        qtbot.keyClick(panel, Qt.Key.Key_J, Qt.KeyboardModifier.ControlModifier | Qt.KeyboardModifier.ShiftModifier)
    assert store.load_calibration(session, BAD_CAMERA).review.status == "rejected"
    assert store.load_calibration(session, "cam1").review.status == "accepted"   # untouched


@pytest.mark.heartbeat_report_only   # 53-54 ms at load 27-30 (README, GUI heartbeat)
def test_manual_corners_clicked_on_a_chart_frame_are_stored(panel, qtbot, session, tmp_path):
    _open(panel, qtbot, session)
    picker = panel.corner_picker
    assert picker.sources == {f"cam{i}": ["colorchecker24", "sg140"] for i in range(1, 9)}
    # a camera that sees the whole chart (the tiny preset's 4:3 frames crop it in some)
    cam = next(f"cam{i}" for i in range(1, 9)
               if np.all((chart_corners(session, f"cam{i}") > 1) & (chart_corners(session, f"cam{i}") < (319, 239))))
    corners = chart_corners(session, cam)
    panel.select_camera(cam)          # the supervisor picks the camera, then the tab:
    with qtbot.waitSignal(panel.frame_loaded, timeout=20000) as loaded:
        panel.tabs.setCurrentWidget(picker)
    assert loaded.args == [cam, "colorchecker24"] and picker.frame.shape == (240, 320, 3)
    viewport = picker.graphics.viewport()
    for x, y in corners:                     # TL, TR, BR, BL, clicked on the frame
        qtbot.mouseClick(viewport, Qt.MouseButton.LeftButton, pos=picker.image_to_widget(x, y))
    np.testing.assert_allclose(picker.corners(), corners, atol=1.0)
    assert len(picker.centres.data) == 24 and "inside its patch" in picker.hint.text()
    panel.activateWindow()
    picker.graphics.setFocus()
    qtbot.waitUntil(lambda: panel.isActiveWindow(), timeout=5000)
    qtbot.keyClick(picker.graphics, Qt.Key.Key_Backspace)         # undo the last corner, place it again
    assert picker.corners() is None
    qtbot.mouseClick(viewport, Qt.MouseButton.LeftButton, pos=picker.image_to_widget(*corners[3]))
    _save_shot(panel, "calibration-corners.png", tmp_path)
    with qtbot.waitSignal(panel.corners_saved, timeout=10000):
        qtbot.mouseClick(picker.save_button, Qt.MouseButton.LeftButton)
    stored = store.manual_corners(session)[cam]["colorchecker24"]
    np.testing.assert_allclose(stored, corners, atol=1.0)

    # the saved corners come back when the frame is shown again, and can be forgotten
    with qtbot.waitSignal(panel.frame_loaded, timeout=20000):
        picker.choose("cam8" if cam != "cam8" else "cam7", "colorchecker24")
    assert picker.corners() is None
    with qtbot.waitSignal(panel.frame_loaded, timeout=20000):
        picker.choose(cam, "colorchecker24")
    np.testing.assert_allclose(picker.corners(), stored)
    with qtbot.waitSignal(panel.corners_saved, timeout=10000):
        qtbot.mouseClick(picker.forget_button, Qt.MouseButton.LeftButton)
    assert store.manual_corners(session) == {}


@pytest.mark.heartbeat_report_only   # 66-158 ms at load 25-30 (README, GUI heartbeat)
def test_report_has_every_camera_its_plots_and_the_thresholds(panel, qtbot, session, tmp_path, heartbeat):
    _open(panel, qtbot, session)
    panel.thresholds_editor.set_value("heldout_median_de", 0.8, 1.6)
    qtbot.waitUntil(lambda: panel.thresholds.heldout_median_de == pytest.approx((0.8, 1.6)), timeout=2000)
    panel.select_camera(BAD_CAMERA)
    with qtbot.waitSignal(panel.resolved, timeout=30000):
        panel.toggle_patch("colorchecker24/orange")
    out = tmp_path / "reports" / "review.html"
    steps = []                                                    # drawn a plot part per step: the
    panel.progress.valueChanged.connect(lambda v: steps.append(v))   # heartbeat holds each < 50 ms
    with qtbot.waitSignal(panel.report_written, timeout=60000):
        panel.export_report(out)
    import itertools

    # the rendering's steps, from its first to the file's write (which restarts at 0)
    render = list(itertools.takewhile(lambda v: v != 0, itertools.dropwhile(lambda v: v == 0, steps)))
    heartbeat.stop()   # what follows is the test reading a 2 MB file (C code holding the GIL: unsampled)
    assert len(render) >= 3 and render == sorted(render)          # progress shown as it rendered, in order
    text = out.read_text(encoding="utf-8")
    for i in range(1, 9):
        assert f"<section id='cam{i}'>" in text
    images = re.findall(r"data:image/png;base64,([A-Za-z0-9+/=]+)", text)
    assert len(images) == 3 + 8 * 5                               # comparison + 5 plots per camera
    assert all(base64.b64decode(b[:20] + "=" * (-len(b[:20]) % 4))[:4] == b"\x89PNG" for b in images)
    assert "Thresholds used" in text and "≤ 0.8" in text and "≤ 1.6" in text
    assert "FAIL" in text and "PASS" in text
    assert "colorchecker24/orange" in text                        # the exclusion is reported
    assert "resolved_from" in text                                # provenance
    assert not list(out.parent.glob("*.tmp*"))                    # written atomically, no leftovers


def test_no_calibrations_damaged_files_and_failures_are_messages(qtbot, window, session, tmp_path):
    from studio.session import Manifest, Session

    panel = _panel(qtbot, window)
    s = Session.open(session)
    empty = tmp_path / "empty"
    Session.create(empty, Manifest("empty", s.manifest.rig))
    _open(panel, qtbot, empty)
    assert "No radiometric calibrations" in panel.message and panel.camera_list.badge("cam1") == "none"

    with qtbot.waitSignal(panel.step_failed, timeout=10000):
        panel.open_session(tmp_path / "no such session")
    assert "failed" in panel.message

    (session / store.calibration_path("cam3")).write_text("{ half a file")
    _open(panel, qtbot, session)
    assert "cam3.json" in panel.message and "unreadable" in panel.message
    assert len(panel.cals) == 7 and panel.camera_list.badge("cam3") == "none"
    panel.select_camera("cam3")
    assert "cam3.json" in panel.message

    def broken_solver(cal, excluded):
        raise RuntimeError("the fit did not converge")

    panel.solver = broken_solver
    panel.select_camera(BAD_CAMERA)
    with qtbot.waitSignal(panel.step_failed, timeout=10000):
        panel.toggle_patch("colorchecker24/orange")
    assert "did not converge" in panel.message and window.errors and "Traceback" in window.errors[-1][2]
    assert store.load_calibration(session, BAD_CAMERA).excluded == []   # the stored file is unchanged
    assert panel.pending() == {"colorchecker24/orange"}                 # still asked for, shown as pending
    panel.review("accepted", "Sam")                                     # no decision on an unsolved state
    assert "not re-solved" in panel.message
    assert store.load_calibration(session, BAD_CAMERA).review.status == "pending"


@pytest.mark.heartbeat_report_only   # 66-158 ms at load 25-30 (README, GUI heartbeat)
def test_screenshot_of_the_review(panel, qtbot, session, tmp_path):
    _open(panel, qtbot, session)
    panel.select_camera(BAD_CAMERA)
    with qtbot.waitSignal(panel.resolved, timeout=30000):
        panel.toggle_patch("colorchecker24/orange")
    panel.patch_table.view.selectRow(panel.patch_table.view_row("colorchecker24/cyan"))   # an outlier
    qtbot.wait(100)
    path = _save_shot(panel, "calibration-review.png", tmp_path)
    assert path.stat().st_size > 50_000
    panel.tabs.setCurrentIndex(1)
    qtbot.wait(50)
    _save_shot(panel, "calibration-patches.png", tmp_path)
    panel.tabs.setCurrentIndex(0)
    panel.response_plot.compare(0, "clear cameras")
    qtbot.wait(50)
    _save_shot(panel, "calibration-compare.png", tmp_path)


def test_chart_layout_and_corner_geometry():
    CHART_CORNERS = np.array([[52.0, 38.0], [268.0, 50.0], [262.0, 204.0], [58.0, 196.0]])
    from studio.gui.calibration.chart_view import chart_layout
    from studio.gui.calibration.corners import homography, project_patch_centres
    from studio.core.charts import chart

    cc = chart("colorchecker24")
    rows, cols, pos = chart_layout(list(cc.patch_names[::-1]), "colorchecker24")
    assert (rows, cols) == (4, 6) and pos == list(range(23, -1, -1))    # placed by name, not table order
    rows, cols, pos = chart_layout(["a", "b", "c", "d", "e"], "a chart the studio does not know")
    assert rows * cols >= 5 and pos == list(range(5))
    square = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float)
    h = homography(square, CHART_CORNERS)
    p = np.column_stack([square, np.ones(4)]) @ h.T
    np.testing.assert_allclose(p[:, :2] / p[:, 2:], CHART_CORNERS, atol=1e-6)
    centres = project_patch_centres("colorchecker24", CHART_CORNERS)
    assert centres.shape == (24, 2)
    assert centres[0, 0] < centres[5, 0] and centres[0, 1] < centres[18, 1]   # row-major from the top-left
