"""The stereo/mesh viewer panel in the real main window, under Xvfb (VTK needs an OpenGL context):
a reconstructed take of a virtual session in every colour mode, presets, picking, playback, a
saved view — and a 500k-triangle take that must keep every GUI-thread stall under 50 ms.

The window, its first 3-D view (an OpenGL context, shaders) and the session are made once per
module, outside the enforced heartbeats; that first-use cost is measured and reported (not
enforced) by its own heartbeat. Screenshots go to docs/img/viewer-*.png.
"""

from __future__ import annotations

import os
import shutil
import time
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.skipif(
    not os.environ.get("DISPLAY") or os.environ.get("QT_QPA_PLATFORM") in ("offscreen", "minimal"),
    reason="VTK's QtInteractor needs an OpenGL context: run under Xvfb (xvfb-run, scripts/test)")

IMG = Path(__file__).resolve().parents[2] / "docs" / "img"
TAKE = "neutral"
FIGURES: dict = {}


def _wait(qapp, cond, timeout=120.0) -> bool:
    t0 = time.perf_counter()
    while not cond():
        if time.perf_counter() - t0 > timeout:
            return False
        qapp.processEvents()
        time.sleep(0.005)
    return True


@pytest.fixture(scope="module")
def viewer(qapp, reconstructed_stereo_shoot, tmp_path_factory):
    """(window, panel, session root): the main window with the viewer in front, showing the
    reconstructed tiny session (plus a 500k-triangle take, ``dense``)."""
    from PySide6.QtCore import QSettings

    from heartbeat import REPORTS, Heartbeat
    from stereo_shoot import add_dense_take
    from studio.gui.main_window import MainWindow

    root = tmp_path_factory.mktemp("viewer") / "shoot"
    shutil.copytree(reconstructed_stereo_shoot, root)
    FIGURES["dense_triangles"] = add_dense_take(root / "session")
    settings = QSettings(str(root.parent / "studio.ini"), QSettings.Format.IniFormat)
    window = MainWindow(settings=settings)
    window.resize(1500, 950)
    window.show()
    _wait(qapp, window.isVisible)
    panel = window.panels["viewer"]
    shown = []
    panel.scene_shown.connect(lambda t, f: shown.append((t, f)))
    beat = Heartbeat("tests/gui/test_viewer.py::first use (3-D view made, session read, first flash)").start()
    t0 = time.perf_counter()
    window.show_panel("viewer")
    window.open_session(root / "session")
    assert _wait(qapp, lambda: bool(shown)), panel.status.text()
    FIGURES["first_flash_s"] = time.perf_counter() - t0
    # the docks settle around the new OpenGL view (a last resize, its framebuffers remade)
    settle = time.perf_counter() + 1.0
    _wait(qapp, lambda: time.perf_counter() > settle)
    report = beat.stop()
    report.report_only = True
    REPORTS.append(report)
    FIGURES["first_use_max_cpu_ms"] = report.max_cpu_s * 1000
    yield window, panel, root
    window.close()


def _shown(qtbot, panel, action, take=None, flash=None, timeout=60000):
    """Do ``action`` and wait until the panel shows (take, flash) (any flash when None)."""
    with qtbot.waitSignal(panel.scene_shown, timeout=timeout,
                          check_params_cb=lambda t, f: (take is None or t == take) and (flash is None or f == flash)):
        action()


def _settle(qtbot, ms=150):
    qtbot.wait(ms)


@pytest.mark.heartbeat_report_only
def test_a_reconstructed_take_in_every_colour_mode(viewer, qtbot, heartbeat, record_property):
    """Every colour mode, the four clouds at once, the rig overview and a pair's view. Measured,
    not enforced: with the clouds drawn too, single software-OpenGL renders reached 51–164 ms of
    GUI-thread time at load average 8–14 on this shared 2-core machine (a render is 5–20 ms when
    the machine is quieter); the 500k-triangle test below is enforced."""
    window, panel, _ = viewer
    assert panel.model.takes() == ["dense", TAKE] or set(panel.model.takes()) == {"dense", TAKE}
    panel.take_box.setCurrentText(TAKE)
    last = panel.model.flashes(TAKE)[-1]
    _shown(qtbot, panel, lambda: panel.timeline.slider.setValue(len(panel.model.flashes(TAKE)) - 1), TAKE, last)
    assert panel.scene.flash == last
    view = panel.scene_view
    assert {"mesh", "camera-clear", "camera-filtered"} <= set(view.actors)
    panel.apply_preset("front")
    means = {}
    for key in ("clear", "filtered", "confidence", "pair", "curvature", "error"):
        panel.set_mode(key)
        _settle(qtbot)
        assert panel.mode_box.currentData() == key
        mapper = view.actors["mesh"].mapper
        assert mapper.GetArrayName() == key
        img = view.grab_image()
        assert img.ndim == 3 and img.std() > 5, key           # something is drawn
        means[key] = img.reshape(-1, img.shape[-1])[:, :3].mean(0)
    # the modes draw differently; a scalar mode has its colour bar, the RGB ones none
    assert np.abs(means["clear"] - means["error"]).max() > 1 and np.abs(means["clear"] - means["filtered"]).max() > 0.5
    assert view._bar_title == "Error to truth (+ behind) (mm)"
    panel.set_mode("clear")
    _settle(qtbot)
    assert view._bar_title is None
    # clouds of each pair, the cameras, the rig overview
    for k in (1, 2, 3, 4):
        panel.show_boxes[k].setChecked(True)
    panel.show_boxes["mesh"].setChecked(False)
    panel.apply_preset("rig")
    _settle(qtbot)
    assert all(view.actors[f"cloud {k}"].GetVisibility() for k in panel.scene.clouds)
    panel.set_mode("pair")
    _settle(qtbot)
    for k in (1, 2, 3, 4):
        panel.show_boxes[k].setChecked(False)
    panel.show_boxes["mesh"].setChecked(True)
    panel.set_mode("clear")
    # each pair's view
    panel.apply_preset("pair 2")
    _settle(qtbot)
    cam = view.plotter.camera
    pc = [c for c in panel.model.cameras.values() if c.pair == 2]
    assert np.allclose(cam.position, np.mean([c.centre for c in pc], axis=0), atol=1e-3)
    panel.apply_preset("front")


def test_picking_shows_six_values_cameras_and_error(viewer, qtbot, heartbeat):
    window, panel, _ = viewer
    if panel.model.take != TAKE:
        _shown(qtbot, panel, lambda: panel.take_box.setCurrentText(TAKE), TAKE)
    panel.apply_preset("front")
    _settle(qtbot)
    scene = panel.scene
    view = panel.scene_view
    # a vertex facing the front view near the middle of the face, seen by two pairs or more
    v = scene.mesh.vertices
    mid = 0.5 * (v.min(0) + v.max(0))
    cand = np.flatnonzero((scene.mesh.support >= 2) & (np.linalg.norm(v[:, :2] - mid[:2], axis=1) < 25))
    i = cand[np.argmax(v[cand, 2])]
    x, y = view.display_point(v[i])
    # a click, through the interactor as the mouse makes it (press and release in place)
    from PySide6.QtCore import QPoint, Qt

    ratio = view.plotter.devicePixelRatioF()
    pos = QPoint(int(round(x / ratio)), int(round(view.plotter.height() - 1 - y / ratio)))
    with qtbot.waitSignal(panel.pick_shown, timeout=5000) as sig:
        qtbot.mouseClick(view.plotter, Qt.MouseButton.LeftButton, pos=pos)
    info = sig.args[0]
    assert info is not None, "the click found no vertex"
    assert np.linalg.norm(info.position - v[i]) < 3 * scene.support_mm
    assert info.six.shape == (6,) and len(info.pairs) >= 1 and len(info.cameras) == 2 * len(info.pairs)
    assert info.error_mm is not None and abs(info.error_mm) < 10
    text = panel.info.text()
    assert "clear RGB" in text and "filtered RGB" in text and "seen by pair" in text and "error to truth" in text
    assert "pick" in view.actors
    # a click on the background picks nothing
    with qtbot.waitSignal(panel.pick_shown, timeout=2000, raising=False) as none:
        qtbot.mouseClick(view.plotter, Qt.MouseButton.LeftButton, pos=QPoint(5, 5))
    assert not none.signal_triggered


def test_the_timeline_plays_the_take(viewer, qtbot, heartbeat):
    _, panel, _ = viewer
    if panel.model.take != TAKE:
        _shown(qtbot, panel, lambda: panel.take_box.setCurrentText(TAKE), TAKE)
    flashes = panel.model.flashes(TAKE)
    seen = []
    panel.scene_shown.connect(lambda t, f: seen.append(f))
    panel.timeline.play()
    qtbot.waitUntil(lambda: len(set(seen)) == len(flashes) and len(seen) > len(flashes), timeout=60000)
    panel.timeline.stop()
    assert set(seen) == set(flashes)
    # in take order, wrapping at the end
    order = [flashes.index(f) for f in seen]
    assert all((b - a) % len(flashes) == 1 for a, b in zip(order, order[1:]))


def test_save_the_view_as_an_image(viewer, qtbot, heartbeat, tmp_path):
    import cv2

    _, panel, _ = viewer
    with qtbot.waitSignal(panel.view_saved, timeout=20000) as sig:
        panel.save_view(tmp_path / "view.png")
    img = cv2.imread(sig.args[0])
    w, h = panel.scene_view.plotter.width(), panel.scene_view.plotter.height()
    ratio = panel.scene_view.plotter.devicePixelRatioF()
    assert img is not None and img.shape[:2] == (int(h * ratio), int(w * ratio)) and img.std() > 5


def test_a_500k_triangle_take_keeps_the_gui_responsive(viewer, qtbot, heartbeat, record_property):
    """Loading (PLY, simplification, colours: in the engine), showing, switching modes, playing and
    picking a 502k-triangle take: the heartbeat fails the test on any GUI-thread stall > 50 ms."""
    window, panel, _ = viewer
    flashes = panel.model.flashes("dense")
    t0 = time.perf_counter()
    _shown(qtbot, panel, lambda: panel.take_box.setCurrentText("dense"), "dense", flashes[0], timeout=180000)
    load_s = time.perf_counter() - t0
    scene = panel.scene
    assert scene.mesh.n_faces == FIGURES["dense_triangles"] > 500_000
    assert scene.display.reduced and len(scene.display.faces) <= 1.3 * scene.budget
    panel.apply_preset("front")
    for key in ("filtered", "confidence", "curvature", "pair", "clear"):
        panel.set_mode(key)
        _settle(qtbot, 100)
    # turn the view (renders of the display mesh)
    cam = panel.scene_view.plotter.camera
    for _ in range(5):
        cam.azimuth += 8
        panel.scene_view.render()
        qtbot.wait(30)
    # play the take (each flash prepared in the engine while the previous one is shown)
    seen = []
    panel.scene_shown.connect(lambda t, f: seen.append(f) if t == "dense" else None)
    t1 = time.perf_counter()
    panel.timeline.play()
    qtbot.waitUntil(lambda: set(seen) >= set(flashes), timeout=240000)
    panel.timeline.stop()
    play_s = time.perf_counter() - t1
    # pick a vertex of the full mesh through the display mesh
    i = int(np.argmax(panel.scene.mesh.vertices[:, 2]))
    info = panel.pick_point(panel.scene.mesh.vertices[i] + 0.1)
    assert info is not None and info.vertex == i and len(info.pairs) >= 1
    FIGURES.update(load_s=load_s, prepare_s=scene.seconds, play_s=play_s / max(len(flashes), 1),
                   shown_triangles=len(scene.display.faces), shown_when_played=len(panel.scene.display.faces),
                   budget_after=panel.model.budget.triangles)
    record_property("viewer_figures", {k: (round(v, 3) if isinstance(v, float) else v) for k, v in FIGURES.items()})
    print("viewer figures:", FIGURES)


@pytest.mark.heartbeat_report_only
def test_screenshots_for_the_docs(viewer, qtbot, heartbeat):
    """The panel as an artist sees it, into docs/img/viewer-*.png. Measured, not enforced: a
    QWidget.grab() of a panel holding an OpenGL view makes Qt read the view back and the next
    render rebuild its framebuffer (≈ 100–160 ms here) — the screenshot's cost, not the viewer's
    (its own Save view reads VTK's pixels: test_save_the_view_as_an_image, enforced)."""
    window, panel, _ = viewer

    def snap(name):
        _settle(qtbot, 250)
        panel.grab().save(str(IMG / f"viewer-{name}.png"))

    _shown(qtbot, panel, lambda: panel.take_box.setCurrentText(TAKE), TAKE)
    last = panel.model.flashes(TAKE)[-1]
    if panel.scene.flash != last:
        _shown(qtbot, panel, lambda: panel.timeline.slider.setValue(len(panel.model.flashes(TAKE)) - 1), TAKE, last)
    panel.apply_preset("front")
    for key in ("clear", "filtered", "error", "pair"):
        panel.set_mode(key)
        snap(key)
    # a picked vertex (the nose tip: the nearest vertex to the cameras' mean centre)
    panel.set_mode("clear")
    v = panel.scene.mesh.vertices
    eye = np.mean([c.centre for c in panel.model.cameras.values()], axis=0)
    panel.pick_point(v[int(np.argmin(np.linalg.norm(v - eye, axis=1)))])
    snap("pick")
    panel.pick_point(v.mean(0) + 1000.0)
    panel.apply_preset("pair 2")
    snap("pair2")
    for k in (1, 2, 3, 4):
        panel.show_boxes[k].setChecked(True)
    panel.show_boxes["mesh"].setChecked(False)
    panel.set_mode("pair")
    panel.apply_preset("rig")
    snap("rig-clouds")
    for k in (1, 2, 3, 4):
        panel.show_boxes[k].setChecked(False)
    panel.show_boxes["mesh"].setChecked(True)
    panel.set_mode("confidence")
    _shown(qtbot, panel, lambda: panel.take_box.setCurrentText("dense"), "dense", timeout=180000)
    panel.apply_preset("front")
    snap("dense")
    panel.set_mode("clear")
    for name in ("clear", "filtered", "error", "pair", "pick", "pair2", "rig-clouds", "dense"):
        assert (IMG / f"viewer-{name}.png").stat().st_size > 10_000, name


def test_a_flash_recorded_meanwhile_appears(viewer, qtbot, heartbeat):
    """The session's manifest changes (another flash reconstructed and recorded): the viewer
    re-reads it and the timeline gains the flash."""
    from studio.reconstruct.artifacts import MESH_KIND
    from studio.session import Artifact

    window, panel, root = viewer
    session = window.studio.session
    before = panel.model.flashes("dense")
    src = session.manifest.artifacts
    mesh = next(a for a in src if a.kind == MESH_KIND and a.params.get("take") == "dense")
    new = Artifact(f"mesh-dense-{99:04d}", MESH_KIND, mesh.path, step="tests", params={"take": "dense", "flash": 99})
    session.add_artifact(new)   # written on this thread in the test; the window re-reads it in the engine
    with qtbot.waitSignal(panel.session_shown, timeout=20000):
        window.reload_session()
    assert panel.model.flashes("dense") == before + [99]
