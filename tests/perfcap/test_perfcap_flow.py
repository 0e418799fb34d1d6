"""The optical-flow tracker on a known scene: a textured spherical cap seen by a stereo pair, moved
by a known rigid motion with a tangential part (what the normal projection cannot follow). The
frames are rendered by the shared rasteriser (studio.core.raster); OpenCV's DIS flow is real."""

from __future__ import annotations

import numpy as np
import pytest
from test_perfcap_units import CENTRE, cap

from studio.core.raster import interpolate, rasterize
from studio.perfcap.flow import FlowParams, FlowTracker, flow_image
from studio.perfcap.track import Tracker
from studio.reconstruct.cameras import Camera
from studio.reconstruct.mesh import FlashMesh, vertex_normals

W, H, F = 400, 300, 900.0


def _look_at(centre: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    z = (target - centre) / np.linalg.norm(target - centre)
    x = np.cross([0.0, 1.0, 0.0], z)
    x /= np.linalg.norm(x)
    r = np.stack([x, np.cross(z, x), z])
    return r, -r @ centre


def _cameras() -> dict[str, Camera]:
    k = np.array([[F, 0, W / 2], [0, F, H / 2], [0, 0, 1]])
    out = {}
    for cid, x, side in (("a", -60.0, "left"), ("b", 60.0, "right")):
        r, t = _look_at(np.array([x, 0.0, 0.0]), CENTRE - [0, 0, 100])
        out[cid] = Camera(cid, k, np.zeros(5), r, t, (W, H), 0, side, side == "right")
    return out


def _pattern(p: np.ndarray) -> np.ndarray:
    """Skin-like texture (0.2–0.8 linear) of material coordinates (K, 3) mm: random sinusoids with
    3–10 mm wavelengths (seeded, the same in every frame)."""
    rng = np.random.default_rng(4)
    dirs = rng.normal(size=(24, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    k = 2 * np.pi / rng.uniform(3.0, 10.0, 24)
    phase = rng.uniform(0, 2 * np.pi, 24)
    return 0.5 + 0.3 * np.sin(p @ (dirs * k[:, None]).T + phase).mean(axis=1) * 2.5


def _render(cam: Camera, vertices: np.ndarray, faces: np.ndarray, material: np.ndarray) -> np.ndarray:
    tri, b0, b1, _ = rasterize(cam.project(vertices), cam.to_camera(vertices)[:, 2], faces, cam.width, cam.height,
                               cull_back=False)
    img = np.zeros((cam.height, cam.width, 3), np.float32)
    m = tri >= 0
    img[m] = _pattern(interpolate(material, faces, tri, b0, b1).astype(np.float64))[:, None]
    return img


def _rigid(x: np.ndarray, angle_deg: float, shift) -> np.ndarray:
    a = np.radians(angle_deg)
    r = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])  # a turn about y
    return (x - CENTRE) @ r.T + CENTRE + np.asarray(shift, float)


@pytest.fixture(scope="module")
def scene():
    m = cap(resolution=72)
    v, f = m.vertices.astype(np.float64), m.faces
    cams = _cameras()
    frames = [v, _rigid(v, 0.8, [0.6, -0.5, 0.3]), _rigid(v, 1.6, [1.2, -1.0, 0.6])]
    images = [{c: _render(cam, x, f, v) for c, cam in cams.items()} for x in frames]
    return v, f, cams, frames, images


def _mesh(x, f) -> FlashMesh:
    x = x.astype(np.float32)
    z = np.zeros((len(x), 3), np.float32)
    return FlashMesh(x, f, vertex_normals(x, f), z, z, np.ones(len(x), np.float32), np.ones(len(x), np.uint8), "t", 0)


def _front(v, cams) -> np.ndarray:
    """Vertices both cameras see head-on (the cap's front, away from its grazing rim)."""
    n = (v - CENTRE) / np.linalg.norm(v - CENTRE, axis=1, keepdims=True)
    return n[:, 2] < -0.8


def test_flow_image_encodes_luminance_with_a_gamma():
    g = flow_image(np.full((2, 2, 3), 0.25, np.float32))
    assert g.dtype == np.uint8 and int(g[0, 0]) == int(round(255 * 0.25 ** (1 / 2.2)))


def test_flow_tracking_follows_tangential_motion_the_normal_projection_misses(scene):
    v, f, cams, frames, images = scene
    tracker = FlowTracker(f, cams, v, images[0])
    front = _front(v, cams)
    prev, prev_images = None, None
    for k in (1, 2):
        res = tracker.track(prev, prev_images, images[k], _mesh(frames[k], f))
        err = np.linalg.norm(res.vertices - frames[k], axis=1)[front]
        assert res.matched[front].mean() > 0.95
        assert np.sqrt(np.mean(err ** 2)) < 0.15, (k, np.sqrt(np.mean(err ** 2)))   # mm, motion ≈ 1–2.2 mm
        assert res.anchored[front].mean() > 0.9          # the reference frames still look alike: anchored
        prev, prev_images = res.vertices, images[k]
    # the normal projection lands on the surface but not on the material point
    normal = Tracker(len(v), f).track(v, _mesh(frames[2], f))
    err_normal = np.linalg.norm(normal.vertices - frames[2], axis=1)[front]
    assert np.sqrt(np.mean(err_normal ** 2)) > 3 * np.sqrt(np.mean(err ** 2))


def test_sequential_flow_carries_on_where_the_anchor_fails(scene):
    """With anchors unusable (a photometric gate no anchor passes after the reference changed
    look), the chain from the previous flash alone still tracks."""
    v, f, cams, frames, images = scene
    dark_ref = {c: 0.3 * im for c, im in images[0].items()}           # the reference looks different
    tracker = FlowTracker(f, cams, v, dark_ref, FlowParams(max_photometric=0.05))
    res1 = FlowTracker(f, cams, v, images[0]).track(None, None, images[1], _mesh(frames[1], f))
    res = tracker.track(res1.vertices, images[1], images[2], _mesh(frames[2], f))
    front = _front(v, cams)
    assert res.anchored[front].mean() < 0.05 and res.matched[front].mean() > 0.95
    err = np.linalg.norm(res.vertices - frames[2], axis=1)[front]
    assert np.sqrt(np.mean(err ** 2)) < 0.2


def test_a_flash_where_the_face_left_the_view_has_nothing_matched(scene):
    v, f, cams, frames, images = scene
    tracker = FlowTracker(f, cams, v, images[0])
    empty = {c: np.zeros_like(im) for c, im in images[1].items()}
    res = tracker.track(None, None, empty, None)
    assert res.matched.mean() < 0.05
    assert np.isfinite(res.vertices).all()
    assert res.summary()["matched"] < 0.05
