"""The reference, the tracker, the atlas and the exports on a known surface (a spherical cap facing
a camera at the origin): fast, no shoot."""

from __future__ import annotations

import numpy as np
import pytest
import pyvista as pv

from studio.perfcap.atlas import rasterize_atlas
from studio.perfcap.export import write_obj, write_usd
from studio.perfcap.reference import ReferenceError, build_reference, load_reference, save_reference
from studio.perfcap.track import Tracker, uniform_laplacian
from studio.reconstruct.mesh import FlashMesh, vertex_normals

CENTRE = np.array([0.0, 0.0, 800.0])


def cap(radius=100.0, centre=CENTRE, resolution=48, hole=False) -> FlashMesh:
    s = pv.Sphere(radius=radius, center=centre, theta_resolution=resolution, phi_resolution=resolution)
    s = s.clip(normal=(0, 0, 1), origin=(0, 0, centre[2] - 30), invert=True).triangulate().clean()
    if hole:  # a small hole on the cap's front, as the fusion leaves where no pair saw
        s = s.remove_points(ind=np.flatnonzero(np.linalg.norm(np.asarray(s.points)[:, :2] - [10, 10], axis=1) < 6)).clean()
    v = np.asarray(s.points, np.float32)
    f = np.asarray(s.faces).reshape(-1, 4)[:, 1:].astype(np.int32)
    z = np.zeros((len(v), 3), np.float32)
    return FlashMesh(v, f, vertex_normals(v, f), z, z, np.ones(len(v), np.float32), np.ones(len(v), np.uint8), "neutral", 0)


@pytest.fixture(scope="module")
def ref():
    # the hole spans ≈ 13 mm (6 mm of removed points plus a ring of 6.5 mm triangles); the rim ≈ 77 mm
    return build_reference(cap(hole=True), np.zeros((1, 3)), atlas_size=128, hole_radius_mm=30)


def test_reference_fills_small_holes_faces_the_camera_and_round_trips(ref, tmp_path):
    assert ref.meta["boundary_edges_after"] < ref.meta["boundary_edges_before_filling"]   # the hole is closed
    assert (np.einsum("ij,ij->i", ref.normals, -ref.vertices) > 0).mean() > 0.95   # the rim looks sideways
    assert ref.uv.min() >= 0 and ref.uv.max() <= 1
    np.testing.assert_array_equal(ref.uv_vertex[ref.uv_faces], ref.faces)
    back = load_reference(save_reference(tmp_path / "ref.npz", ref))
    np.testing.assert_array_equal(back.faces, ref.faces)
    assert back.meta == ref.meta
    (tmp_path / "bad.npz").write_bytes(b"not a zip")
    with pytest.raises(ReferenceError, match="bad.npz"):
        load_reference(tmp_path / "bad.npz")


def test_an_empty_mesh_is_refused_by_name():
    m = cap()
    m.faces = m.faces[:0]
    with pytest.raises(ReferenceError, match="flash 0"):
        build_reference(m, np.zeros((1, 3)))


def test_tracking_lands_on_a_moved_surface(ref):
    tracker = Tracker(ref.n_vertices, ref.faces)
    moved = CENTRE + [0.4, -0.3, 0.8]
    res = tracker.track(ref.vertices, cap(radius=101.0, centre=moved))
    radial = np.linalg.norm(res.vertices - moved, axis=1) - 101.0
    assert res.matched.mean() > 0.95
    assert np.sqrt(np.mean(radial[res.matched] ** 2)) < 0.05            # on the new surface (mm)
    # a flash that sees nothing near the reference: nothing matched, vertices stay where they were
    far = tracker.track(ref.vertices, cap(centre=CENTRE + [0, 0, 300]))
    assert far.matched.mean() == 0 and np.allclose(far.vertices, ref.vertices)


def test_laplacian_rows_sum_to_zero(ref):
    lap = uniform_laplacian(ref.n_vertices, ref.faces)
    assert np.abs(lap @ np.ones(ref.n_vertices)).max() < 1e-12


def test_atlas_texels_lie_on_the_surface(ref):
    sampler = rasterize_atlas(ref)
    p, n = sampler.points(ref.vertices)
    assert len(p) > 0.3 * 128 ** 2
    assert np.abs(np.linalg.norm(p - CENTRE, axis=1) - 100.0).max() < 0.5        # chords, the flat hole fill
    assert (np.einsum("ij,ij->i", n, (p - CENTRE) / 100.0) > 0.99).mean() > 0.99   # outward: to the camera


def test_obj_and_usd_open_in_their_readers(ref, tmp_path):
    from pxr import Usd, UsdGeom

    moved = ref.vertices + [0.0, 0.0, 1.0]
    obj = write_obj(tmp_path / "mesh.obj", ref, moved, "clear.png")
    mesh = pv.read(obj)
    assert mesh.n_cells == len(ref.faces) and mesh.active_texture_coordinates is not None
    assert "map_Kd clear.png" in (tmp_path / "mesh.mtl").read_text()
    usd = write_usd(tmp_path / "take.usda", ref, {3: ref.vertices, 4: moved}, fps=29.97, textures={3: "a.png", 4: "b.png"})
    stage = Usd.Stage.Open(str(usd))
    pts = UsdGeom.Mesh(stage.GetPrimAtPath("/Take/Face")).GetPointsAttr()
    assert pts.GetTimeSamples() == [3.0, 4.0]
    np.testing.assert_allclose(np.asarray(pts.Get(4)), moved, atol=1e-4)
