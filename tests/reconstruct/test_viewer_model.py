"""The viewer's Qt-free rules (studio.app.viewer) and its geometry (studio.reconstruct.display,
evaluate.TruthErrors) on a reconstructed tiny session and on synthetic meshes."""

from __future__ import annotations

import numpy as np
import pytest

from studio.app.viewer import MODES, ViewerModel
from studio.reconstruct.display import display_mesh, display_rgb8, frustum_points
from studio.reconstruct.evaluate import TruthErrors, mesh_depth_errors, rig_to_truth, truth_errors_for
from studio.reconstruct.mesh import FlashMesh, vertex_normals
from studio.session import Session

TAKE = "neutral"


@pytest.fixture(scope="module")
def model(reconstructed_stereo_shoot):
    s = Session.open(reconstructed_stereo_shoot / "session", check_files=False)
    flashes, cams, problems = ViewerModel.read_session(s)
    m = ViewerModel()
    m.truth = truth_errors_for(s.root, cams)
    m.set_session(s, flashes, cams, problems)
    return m


def test_the_session_lists_its_reconstructed_flashes_and_cameras(model):
    assert model.takes() == [TAKE] and model.flashes() == model.flashes(TAKE) and len(model.flashes()) == 3
    assert sorted(model.cameras) == [f"cam{i}" for i in range(1, 9)] and model.camera_problems == []
    assert [m.key for m in model.available_modes()] == list(MODES)   # error too: a virtual session
    with pytest.raises(ValueError, match="has no reconstruction"):
        model.set_take("anger")
    # playback order wraps
    fl = model.flashes()
    model.set_flash(fl[-1])
    assert model.step(1) == fl[0] and model.step(-1) == fl[-2]


def test_a_prepared_flash_has_every_mode_and_its_error_to_truth(model):
    f = model.flashes()[-1]
    scene = model.prepare(None, TAKE, f, max_triangles=10 ** 6)   # shown whole
    assert model.cached(TAKE, f) is scene
    n = len(scene.display.vertices)
    assert scene.display.reduced is False and n == scene.mesh.n_vertices
    for key, vals in scene.mesh_values.items():
        assert len(vals) == n, key
    assert scene.mesh_values["clear"].dtype == np.uint8 and scene.mesh_values["clear"].shape == (n, 3)
    # the filter darkens the filtered camera's view: both shown with one exposure
    assert scene.mesh_values["filtered"].mean() < scene.mesh_values["clear"].mean()
    assert set(np.unique(scene.mesh_values["pair"])) <= {1, 2, 3, 4}
    # per-vertex error to truth agrees with the benchmark's depth error (another method: the mesh
    # rasterised into each clear camera) in sign and size
    gt = model.truth.gt
    me = mesh_depth_errors(gt, TAKE, f, scene.mesh.vertices, scene.mesh.faces)
    err = scene.errors[np.isfinite(scene.errors)]
    assert np.sign(np.median(err)) == np.sign(me["mean_signed"])
    assert 0.3 < np.median(np.abs(err)) / me["median"] < 3.0, (np.median(np.abs(err)), me["median"])
    lo, hi = scene.ranges["error"]
    assert lo == -hi and 0.1 <= hi <= 3.0
    # the clouds of the pairs that made the mesh, subsampled for display
    assert set(scene.clouds) == set(scene.mesh.meta["pairs"]) and all(len(p) > 1000 for p, _ in scene.clouds.values())


def test_picking_a_vertex_gives_its_six_values_cameras_and_error(model):
    f = model.flashes()[-1]
    scene = model.prepare(None, TAKE, f)
    i = int(np.argmax(scene.mesh.support))          # a vertex several pairs saw
    info = model.pick(scene, scene.mesh.vertices[i] + 0.05)
    assert info.vertex == i and np.allclose(info.six, scene.mesh.six()[i])
    assert len(info.pairs) == scene.mesh.support[i] >= 2
    assert len(info.cameras) == 2 * len(info.pairs) and all(model.cameras[c].pair in info.pairs for c in info.cameras)
    assert info.error_mm == pytest.approx(float(scene.errors[i]))
    text = "\n".join(info.lines())
    assert "clear RGB" in text and "filtered RGB" in text and "error to truth" in text
    # far from the mesh: nothing picked
    assert model.pick(scene, scene.mesh.vertices.mean(0) + 500.0) is None


def test_presets_look_at_the_subject(model):
    scene = model.prepare(None, TAKE, model.flashes()[0])
    views = model.presets(scene)
    assert set(views) == {"front", "rig", "pair 1", "pair 2", "pair 3", "pair 4"}
    centre = 0.5 * (scene.mesh.vertices.min(0) + scene.mesh.vertices.max(0))
    for name, v in views.items():
        d = v.focal_point - v.position
        to_subject = centre - v.position
        cos = d @ to_subject / np.linalg.norm(d) / np.linalg.norm(to_subject)
        assert cos > 0.9, name                          # the subject is near the view's centre
        assert abs(np.linalg.norm(v.up) - 1) < 1e-6 and abs(v.up @ d) / np.linalg.norm(d) < 0.3, name
    # each pair's view starts between its cameras
    for k in (1, 2, 3, 4):
        pc = [c for c in model.cameras.values() if c.pair == k]
        assert np.allclose(views[f"pair {k}"].position, np.mean([c.centre for c in pc], axis=0))


def test_frustums_project_onto_the_image_corners(model):
    cam = model.cameras["cam1"]
    f = frustum_points(cam, 200.0)
    assert np.allclose(f[0], cam.centre)
    px = cam.project(f[1:]) if not np.any(cam.dist) else None
    z = cam.to_camera(f[1:])[:, 2]
    assert np.allclose(z, 200.0)
    if px is not None:
        assert np.allclose(px, [[-0.5, -0.5], [cam.width - 0.5, -0.5], [cam.width - 0.5, cam.height - 0.5],
                                [-0.5, cam.height - 0.5]], atol=1e-6)


def test_truth_errors_sign_and_frame_alignment(model):
    """A true surface pushed 0.5 mm inward reads +0.5 mm (behind), outward −0.5; a calibration
    whose rig frame is moved (rotated, shifted) is aligned back onto the truth."""
    from dataclasses import replace

    import cv2

    gt = model.truth.gt
    v = np.asarray(gt.vertices(TAKE)[0], float)
    n = vertex_normals(v, np.asarray(gt.mesh().faces)).astype(float)
    eye = np.mean([c.centre for c in gt.cameras.values()], axis=0)
    n[np.sum(n * (eye - v), 1) < 0] *= -1
    assert np.nanmedian(model.truth(TAKE, 0, v - 0.5 * n)) == pytest.approx(0.5, abs=0.01)
    assert np.nanmedian(model.truth(TAKE, 0, v + 0.5 * n)) == pytest.approx(-0.5, abs=0.01)
    # the calibration's rig frame = truth moved by (Rm, tm): points in it come back onto the truth
    Rm, _ = cv2.Rodrigues(np.array([0.1, -0.2, 0.05]))
    tm = np.array([30.0, -12.0, 400.0])
    moved = {cid: replace(c, R=c.R @ Rm.T, t=c.t - c.R @ Rm.T @ tm) for cid, c in model.cameras.items()}
    R, t, rms = rig_to_truth(moved, gt.cameras)
    assert rms < 1e-6 and np.allclose(R, Rm.T, atol=1e-9)
    other = TruthErrors(gt.root, moved)
    assert np.nanmedian(other(TAKE, 0, (v - 0.5 * n) @ Rm.T + tm)) == pytest.approx(0.5, abs=0.01)


def test_a_dense_mesh_is_simplified_within_the_budget_and_keeps_its_values():
    """A 500k-triangle cap → about the display budget; each display vertex reads the nearest full
    vertex, so colours stay those of the full mesh."""
    from stereo_shoot import add_dense_take  # noqa: F401  (the same generator as the GUI test)

    n = 502
    u, v = np.meshgrid(np.linspace(-1, 1, n), np.linspace(-1, 1, n))
    verts = np.c_[90 * u.ravel(), 120 * v.ravel(), 40 * np.clip(1 - u.ravel() ** 2 - v.ravel() ** 2, 0, None)]
    idx = np.arange(n * n).reshape(n, n)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, 1:].ravel(), idx[1:, :-1].ravel()
    faces = np.concatenate([np.c_[a, b, c], np.c_[a, c, d]]).astype(np.int32)
    verts = verts.astype(np.float32)
    colour = np.c_[u.ravel(), v.ravel(), np.zeros(n * n)].astype(np.float32) * 0.5 + 0.5
    mesh = FlashMesh(verts, faces, vertex_normals(verts, faces), colour, colour, np.ones(n * n, np.float32),
                     np.ones(n * n, np.uint8))
    disp = display_mesh(mesh, 150_000)
    assert mesh.n_faces > 500_000 and disp.reduced
    assert 0.5 * 150_000 < len(disp.faces) <= 1.3 * 150_000, len(disp.faces)
    gap = np.linalg.norm(verts[disp.source] - disp.vertices, axis=1)
    assert np.percentile(gap, 99) < 1.0            # mm: the full mesh's spacing is ≈ 0.4 mm
    assert np.abs(colour[disp.source][:, :2] - (disp.vertices[:, :2] / [180, 240] + 0.5)).max() < 0.02
    # small meshes are shown as they are
    assert display_mesh(mesh, 10 ** 6).reduced is False
    # display colours: sRGB-encoded, clipped
    rgb = display_rgb8(np.array([[0.0, 0.18, 1.0], [2.0, -1.0, np.nan]]))
    assert rgb.tolist() == [[0, 118, 255], [255, 0, 0]]


def test_screenshots_are_written_atomically(tmp_path):
    img = np.zeros((20, 30, 3), np.uint8)
    img[..., 0] = 200
    out = ViewerModel.save_image(None, img, tmp_path / "view.png")
    import cv2

    back = cv2.imread(str(out))
    assert back.shape == (20, 30, 3) and back[0, 0, 2] == 200 and list(tmp_path.iterdir()) == [out]


def test_the_display_budget_follows_what_rendering_costs():
    from studio.app.viewer import DisplayBudget

    b = DisplayBudget(start=40_000, target_s=0.015)
    for _ in range(9):                       # 40k triangles in 30 ms: 0.75 µs each → 20k
        b.rendered(0.030, 40_000)
    assert b.triangles == 20_000
    for _ in range(9):                       # a GPU: 40k in 1 ms → capped at the high end
        b.rendered(0.001, 40_000)
    assert b.triangles == b.high
    b.rendered(0.3, 40_000)                  # a slow frame (a loaded machine) lowers it at once
    assert b.triangles < 20_000
    for _ in range(9):                       # and cheap frames bring it back
        b.rendered(0.001, 40_000)
    assert b.triangles == b.high
    assert DisplayBudget(start=1234).rendered(0.01, 10) == 1234   # nothing drawn: unchanged
