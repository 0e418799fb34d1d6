"""The virtual subject: head mesh, expressions, blood; mesh files."""

from __future__ import annotations

import numpy as np
import pytest

from studio.synth.expressions import EXPRESSIONS, TakeMotion, au_displacement, expression
from studio.synth.face_layout import DEFAULT_LAYOUT as L
from studio.synth.face_mesh import make_face_mesh, place_on_head
from studio.synth.mesh_io import MeshError, read_mesh, write_obj, write_ply
from studio.synth.skin_maps import make_skin_maps


@pytest.fixture(scope="module")
def mesh():
    return make_face_mesh(161)


@pytest.fixture(scope="module")
def maps():
    return make_skin_maps(128, seed=2)


def test_head_mesh(mesh):
    assert mesh.n_faces >= 50_000 and mesh.vertices.dtype == np.float32
    assert mesh.uv.min() >= 0 and mesh.uv.max() <= 1
    n = mesh.normals()
    # normals point outward: away from the head's axis (at eye level, y≈0)
    radial = mesh.vertices.copy()
    radial[:, 1] = 0
    assert (np.einsum("ij,ij->i", n, radial) > 0).mean() > 0.97
    # anatomy: the nose tip is the most forward point; the eyes sit in sockets; lips protrude
    tip, _ = place_on_head(0.0, L.nose_tip_y)
    eye, _ = place_on_head(L.eye_x + 20.0, L.eye_y)  # lateral orbit rim region vs nose
    assert tip[2] == pytest.approx(mesh.vertices[:, 2].max(), abs=1.0)
    assert tip[2] - eye[2] > 15.0
    lip, _ = place_on_head(0.0, L.mouth_y + 3.0)
    sulcus, _ = place_on_head(0.0, L.mouth_y - 16.0)
    assert lip[2] > sulcus[2] + 3.0
    # face size: ≈ 150 mm wide, ≈ 190 mm chin to hairline
    chin, _ = place_on_head(0.0, L.chin_y)
    hair, _ = place_on_head(0.0, L.hairline_y)
    assert 160 < hair[1] - chin[1] < 215
    assert 130 < np.ptp(mesh.vertices[:, 0]) < 170


@pytest.mark.parametrize("name", [e for e in EXPRESSIONS if e != "neutral"])
def test_expressions_start_neutral_and_move(mesh, maps, name):
    m = TakeMotion(mesh, name, 2.0, seed=1, hemoglobin0=maps.hemoglobin, regions=maps.regions)
    np.testing.assert_allclose(m.vertices(0.0), mesh.vertices, atol=1e-4)
    np.testing.assert_array_equal(m.hemoglobin(maps.hemoglobin, 0.0), np.maximum(maps.hemoglobin, 0.0005))
    apex = m.apex_displacement
    assert 3.0 < np.linalg.norm(apex, axis=1).max() < 16.0  # mm
    assert m.geometry_weight(2.0) == 1.0 and m.emotion_weight(0.2) == 0.0


def test_expression_specific_motion_and_blood(mesh, maps):
    x, y = mesh.face_mm()
    corners = (np.abs(np.abs(x) - L.mouth_rx) < 3) & (np.abs(y - L.mouth_y) < 3)
    joy = TakeMotion(mesh, "joy", 2.0, 1, maps.hemoglobin, maps.regions, head_motion=False)
    sad = TakeMotion(mesh, "sadness", 2.0, 1, maps.hemoglobin, maps.regions, head_motion=False)
    up = np.array([0.0, 1.0, 0.0])
    assert (joy.apex_displacement[corners] @ up).mean() > 2.0     # smile lifts the mouth corners
    assert (sad.apex_displacement[corners] @ up).mean() < -1.5    # sadness pulls them down
    face = maps.regions["face"] > 0.9
    cheeks = maps.regions["cheeks"] > 0.9
    h0 = maps.hemoglobin
    def change(name, region):
        m = TakeMotion(mesh, name, 2.0, 1, h0, maps.regions)
        return m.hemoglobin(h0, 2.0)[region].mean() - h0[region].mean()
    assert change("anger", cheeks) > 0.004      # anger flushes the cheeks (+0.006 at the apex)
    assert change("fear", face) < -0.001        # fear pales the face (−25 % of the blood)
    assert abs(change("surprise", face)) < abs(change("fear", face))
    with pytest.raises(KeyError, match="unknown expression 'smirk'"):
        expression("smirk")
    with pytest.raises(KeyError, match="not modelled"):
        au_displacement(99, 0.0, 0.0)


def test_mesh_files_round_trip(tmp_path):
    small = make_face_mesh(21)
    for name, writer in (("head.ply", write_ply), ("head.obj", write_obj)):
        path = tmp_path / name
        writer(path, small.vertices, small.faces, small.uv)
        back = read_mesh(path)
        np.testing.assert_allclose(back.vertices, small.vertices, atol=1e-4)
        np.testing.assert_array_equal(back.faces, small.faces)
        np.testing.assert_allclose(back.uv, small.uv, atol=1e-6)
    # an ASCII PLY with a quad and s/t UVs
    (tmp_path / "quad.ply").write_text(
        "ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\n"
        "property float s\nproperty float t\nelement face 1\nproperty list uchar int vertex_indices\n"
        "end_header\n0 0 0 0 0\n1 0 0 1 0\n1 1 0 1 1\n0 1 0 0 1\n4 0 1 2 3\n")
    quad = read_mesh(tmp_path / "quad.ply")
    assert quad.n_faces == 2 and quad.uv.shape == (4, 2)


@pytest.mark.parametrize("text, message", [
    ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n", "no UV"),
    ("v 0 0 0\nvt 0 0\nf 1/1 2/1 3/1\n", "missing vertex"),
    ("v 0 0 zero\n", "cannot parse"),
])
def test_bad_obj(tmp_path, text, message):
    p = tmp_path / "bad.obj"
    p.write_text(text)
    with pytest.raises(MeshError, match=message):
        read_mesh(p)


def test_bad_mesh_files(tmp_path):
    with pytest.raises(MeshError, match="unsupported mesh format"):
        p = tmp_path / "head.stl"
        p.write_text("solid")
        read_mesh(p)
    p = tmp_path / "nouv.ply"
    small = make_face_mesh(9)
    write_ply(p, small.vertices, small.faces)
    with pytest.raises(MeshError, match="no per-vertex UVs"):
        read_mesh(p)
