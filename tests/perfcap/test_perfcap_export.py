"""``studio export``: the processed tiny shoot as a USD scene, opened with pxr.Usd.Stage.Open and
checked against what perfcap wrote and against the geometric calibration."""

from __future__ import annotations

import contextlib
import io
import json

import numpy as np
import pytest

from studio.session import Session
from studio.session.exr import read_exr

pytestmark = pytest.mark.timeout(1800)  # the shared fixture renders and processes the shoot (minutes)


def _export(args):
    from studio.cli import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(["export", *map(str, args), "--quiet"])
    return code, out.getvalue(), err.getvalue()


@pytest.fixture(scope="module")
def exported(processed, tmp_path_factory):
    shoot, _ = processed
    usd = tmp_path_factory.mktemp("export") / "anger.usdc"
    code, out, err = _export([shoot.session, "--take", "anger", "--usd", usd, "--json"])
    assert code == 0, err
    return Session.open(shoot.session), usd, json.loads(out)["exports"][0]


def test_the_scene_opens_with_the_mesh_sampled_per_flash(exported):
    from pxr import Usd, UsdGeom

    session, usd, summary = exported
    root = session.root / "perfcap" / "anger"
    flashes = json.loads((root / "summary.json").read_text())["vertex_flashes"]
    verts = np.load(root / "vertices.npy")
    stage = Usd.Stage.Open(str(usd))
    assert stage is not None and stage.GetDefaultPrim().GetPath() == "/Take"
    assert UsdGeom.GetStageMetersPerUnit(stage) == pytest.approx(0.001)
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.y
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/Take/Face"))
    pts = mesh.GetPointsAttr()
    assert [int(t) for t in pts.GetTimeSamples()] == flashes
    for i, f in enumerate(flashes):
        np.testing.assert_allclose(np.array(pts.Get(Usd.TimeCode(f))), verts[i], atol=1e-3)
    st = UsdGeom.PrimvarsAPI(mesh).GetPrimvar("st")
    assert st.GetInterpolation() == UsdGeom.Tokens.faceVarying
    assert len(st.GetIndices()) == len(mesh.GetFaceVertexIndicesAttr().Get())
    uv = np.array(st.Get())
    assert uv.min() >= 0.0 and uv.max() <= 1.0
    assert summary["flashes"] == len(flashes) and stage.GetTimeCodesPerSecond() == summary["fps"]


def test_every_look_is_bound_through_usdshade_to_exr_files_per_flash(exported):
    from pxr import Usd, UsdShade

    from studio.core.images import MAP_UNITS

    session, usd, summary = exported
    stage = Usd.Stage.Open(str(usd))
    face = stage.GetPrimAtPath("/Take/Face")
    vset = face.GetVariantSets().GetVariantSet("look")
    assert vset.GetVariantSelection() == "clear"
    assert set(vset.GetVariantNames()) == {"clear", "filtered", "hemoglobin", "melanin", "delta_hemoglobin",
                                           "relative_change", "uncertainty"}
    flashes = [int(t) for t in face.GetAttribute("points").GetTimeSamples()]
    textures = read_exr(session.root / "perfcap" / "anger" / f"flash-{flashes[-1]:04d}" / "textures.exr")
    for look in vset.GetVariantNames():
        vset.SetVariantSelection(look)
        mat, _ = UsdShade.MaterialBindingAPI(face).ComputeBoundMaterial()
        assert mat, look
        surface = mat.ComputeSurfaceSource()[0]
        assert surface.GetIdAttr().Get() == "UsdPreviewSurface"
        tex = UsdShade.Shader(surface.GetInput("diffuseColor").GetConnectedSources()[0][0].source.GetPrim())
        assert tex.GetIdAttr().Get() == "UsdUVTexture"
        assert tex.GetInput("st").GetConnectedSources()[0][0].source.GetPrim().GetAttribute(
            "info:id").Get() == "UsdPrimvarReader_float2"
        file_attr = tex.GetInput("file").GetAttr()
        assert [int(t) for t in file_attr.GetTimeSamples()] == flashes, look
        last = file_attr.Get(Usd.TimeCode(flashes[-1]))
        path = usd.parent / last.path
        assert path.suffix == ".exr" and path.is_file(), last
        assert f"{flashes[-1]:04d}" in path.name
        data = read_exr(path)
        valid = textures["valid"] > 0.5
        if look == "clear":
            np.testing.assert_array_equal(data["R"][valid], textures["R"][valid])
            np.testing.assert_array_equal(data["A"] > 0.5, valid)
        elif look == "filtered":
            np.testing.assert_array_equal(data["B"][valid], textures["Bf"][valid])
        else:
            import OpenEXR

            with OpenEXR.File(str(path)) as f:
                assert f.header()["studio_units"] == MAP_UNITS[look]
            stored = read_exr(session.root / "perfcap" / "anger" / f"flash-{flashes[-1]:04d}" / "maps" / f"{look}.exr")["Y"]
            ok = valid & np.isfinite(stored)
            np.testing.assert_array_equal(data["Y"][ok], stored[ok])
            assert np.isfinite(data["Y"]).all()  # gutters filled: no NaN for a renderer's filter
            lo, hi = mat.GetPrim().GetCustomDataByKey("studio:range")
            assert hi > lo and tex.GetInput("scale").Get()[0] == pytest.approx(1.0 / (hi - lo))


def test_the_cameras_project_like_the_geometric_calibration(exported):
    """A face point seen through each USD camera (Gf frustum, world space: /Take's turn included)
    lands on the pixel OpenCV's projection of the calibration gives (distortion left out: the USD
    camera is the pinhole part)."""
    import cv2
    from pxr import Gf, Usd, UsdGeom

    from studio.calibration.geometric.store import load_rig_geometry

    session, usd, summary = exported
    stage = Usd.Stage.Open(str(usd))
    geo = load_rig_geometry(session)
    assert set(summary["cameras"]) == set(geo)
    face = UsdGeom.Mesh(stage.GetPrimAtPath("/Take/Face"))
    t = Usd.TimeCode(int(face.GetPointsAttr().GetTimeSamples()[0]))
    X = np.ascontiguousarray(np.array(face.GetPointsAttr().Get(t), np.float64)[::97])
    to_world = face.ComputeLocalToWorldTransform(t)
    for cid, g in geo.items():
        cam = UsdGeom.Camera(stage.GetPrimAtPath(summary["cameras"][cid]))
        gf = cam.GetCamera(t)
        frustum = gf.frustum
        m = frustum.ComputeViewMatrix() * frustum.ComputeProjectionMatrix()
        W, H = g.size
        got = []
        for x in X:
            ndc = m.Transform(to_world.Transform(Gf.Vec3d(*x)))
            got.append(((ndc[0] + 1) / 2 * W - 0.5, (1 - ndc[1]) / 2 * H - 0.5))
        want, _ = cv2.projectPoints(X, cv2.Rodrigues(g.R)[0], g.t, g.K, None)
        np.testing.assert_allclose(np.array(got), want.reshape(-1, 2), atol=1e-3, err_msg=cid)
        centre = np.array(cam.ComputeLocalToWorldTransform(t).ExtractTranslation())
        np.testing.assert_allclose(centre, np.array(to_world.Transform(Gf.Vec3d(*(-g.R.T @ g.t)))), atol=1e-6)
        np.testing.assert_allclose(np.array(cam.GetPrim().GetAttribute("studio:distortion").Get()), g.dist)


def test_obj_and_ply_per_flash_open_with_their_uvs(exported):
    import pyvista as pv

    from studio.perfcap.reference import load_reference

    session, usd, summary = exported
    ref = load_reference(session.root / "perfcap" / "reference.npz")
    files = usd.parent / f"{usd.stem}_files"
    plys = sorted((files / "ply").glob("face.*.ply"))
    objs = sorted((files / "obj").glob("face.*.obj"))
    assert len(plys) == len(objs) == summary["flashes"]
    for p in (plys[0], objs[-1]):
        mesh = pv.read(p)
        assert mesh.n_cells == len(ref.faces)
        assert mesh.active_texture_coordinates is not None
    ply = pv.read(plys[0])
    np.testing.assert_allclose(np.asarray(ply.active_texture_coordinates), ref.uv, atol=1e-6)


def test_the_export_is_recorded_in_the_session(processed, exported):
    session, usd, summary = exported
    fresh = Session.open(session.root)
    records = [a for a in fresh.manifest.artifacts if a.kind == "perfcap-export"]
    outside = [a for a in records if a.params.get("usd") == str(usd)]
    assert len(outside) == 1 and outside[0].path.startswith("exports/anger/")  # the record; the scene is outside
    record = json.loads(fresh.path(outside[0].path).read_text())
    assert record["usd"] == str(usd) and len(record["files"]["hemoglobin"]) == summary["flashes"]
    # the default destination is inside the session: the scene itself is recorded too
    code, out, err = _export([session.root, "--take", "neutral", "--no-obj", "--no-ply", "--maps", "hemoglobin"])
    assert code == 0, err
    assert "neutral" in out and "looks (variant set 'look'): clear, filtered, hemoglobin" in out
    names = {a.name: a for a in Session.open(session.root).manifest.artifacts if a.kind == "perfcap-export"}
    assert names["perfcap-export-neutral-neutral-usd"].path == "exports/neutral/neutral.usdc"


def test_bad_requests_are_named_and_a_cancel_leaves_no_scene(processed, tmp_path):
    from studio.engine import Cancelled
    from studio.perfcap.export_take import export_take

    shoot, _ = processed
    code, _, err = _export([shoot.session, "--take", "nosuch"])
    assert code == 2 and "no take 'nosuch'" in err
    code, _, err = _export([shoot.session, "--take", "anger", "--usd", tmp_path / "a.abc"])
    assert code == 2 and ".usdc" in err
    code, _, err = _export([shoot.session, "--take", "anger", "--maps", "hemoglobin,oxygen"])
    assert code == 2 and "oxygen" in err

    class StopAfterFirstFlash:
        cancel_requested = False

        def check_cancel(self):
            pass

        def subrange(self, a, b):
            return self

        def progress(self, fraction, message=""):
            if "(2/" in message:
                raise Cancelled("test")

    usd = tmp_path / "cancelled.usdc"
    with pytest.raises(Cancelled):
        export_take(StopAfterFirstFlash(), shoot.session, "anger", usd)
    assert not usd.exists()
    assert not any(a.params.get("usd") == str(usd) for a in Session.open(shoot.session).manifest.artifacts)


def _render_looks(usd, out, looks=("clear", "hemoglobin", "delta_hemoglobin"), camera="cam1"):
    """The exported scene read back with pxr and drawn by VTK through its own USD camera, one look
    per view (the material's texture file at the last flash, its scale/bias): docs/img/export-usd.png."""
    import pyvista as pv
    from matplotlib import colormaps
    from pxr import Gf, Usd, UsdGeom, UsdShade

    stage = Usd.Stage.Open(str(usd))
    face_prim = stage.GetPrimAtPath("/Take/Face")
    face = UsdGeom.Mesh(face_prim)
    t = Usd.TimeCode(face.GetPointsAttr().GetTimeSamples()[-1])
    to_world = np.array(face.ComputeLocalToWorldTransform(t))
    pts = np.array(face.GetPointsAttr().Get(t), np.float64) @ to_world[:3, :3] + to_world[3, :3]
    tri = np.array(face.GetFaceVertexIndicesAttr().Get()).reshape(-1, 3)
    st = UsdGeom.PrimvarsAPI(face).GetPrimvar("st")
    uv = np.array(st.Get())[np.array(st.GetIndices())]
    corners = pts[tri.ravel()]
    mesh = pv.PolyData(corners, np.hstack([np.full((len(tri), 1), 3), np.arange(3 * len(tri)).reshape(-1, 3)]).ravel())
    mesh.active_texture_coordinates = uv.astype(np.float32)
    cam = UsdGeom.Camera(stage.GetPrimAtPath(f"/Take/Rig/{camera}"))
    m = cam.ComputeLocalToWorldTransform(t)
    pos = np.array(m.ExtractTranslation())
    fwd = np.array(m.TransformDir(Gf.Vec3d(0, 0, -1)))
    up = np.array(m.TransformDir(Gf.Vec3d(0, 1, 0)))
    g = cam.GetCamera(t)
    vfov = float(np.degrees(2 * np.arctan(g.verticalAperture / 2 / g.focalLength)))
    vset = face_prim.GetVariantSets().GetVariantSet("look")
    plotter = pv.Plotter(off_screen=True, shape=(1, len(looks)), window_size=(440 * len(looks), 520), border=False)
    for k, look in enumerate(looks):
        vset.SetVariantSelection(look)
        mat, _ = UsdShade.MaterialBindingAPI(face_prim).ComputeBoundMaterial()
        tex = UsdShade.Shader(mat.ComputeSurfaceSource()[0].GetInput("diffuseColor").GetConnectedSources()[0][0]
                              .source.GetPrim())
        data = read_exr(usd.parent / tex.GetInput("file").GetAttr().Get(t).path)
        scale = tex.GetInput("scale").Get() if tex.GetInput("scale") else None
        if "Y" in data:
            v = np.clip(data["Y"] * scale[0] + tex.GetInput("bias").Get()[0], 0, 1)
            cmap = "coolwarm" if look == "delta_hemoglobin" else "inferno"
            rgb = colormaps[cmap](v)[..., :3]
        else:
            rgb = np.stack([data[c] for c in "RGB"], -1)
            rgb = np.clip(rgb / np.percentile(rgb[data["A"] > 0.5], 99), 0, 1) ** (1 / 2.2)
        plotter.subplot(0, k)
        plotter.set_background("#1e1e1e")
        plotter.add_mesh(mesh, texture=pv.Texture(np.ascontiguousarray((rgb * 255).astype(np.uint8))),
                         smooth_shading=False, lighting=False)
        plotter.add_text(f"look: {look}", font_size=10, color="white")
        plotter.camera.position, plotter.camera.focal_point, plotter.camera.up = pos, pos + 500 * fwd, up
        plotter.camera.view_angle = vfov
        plotter.camera.zoom(1.3)   # the rig camera sees the head and shoulders; the face fills the view
    vset.SetVariantSelection("clear")
    plotter.screenshot(str(out))
    plotter.close()
    return out


def test_the_scene_renders_through_its_own_camera(exported, tmp_path):
    """Drawn from the scene alone (pxr reads, VTK draws): the face covers the middle of the rig
    camera's view in every look — the camera, the mesh and the bindings agree."""
    import os

    from PIL import Image

    _, usd, _ = exported
    out = _render_looks(usd, tmp_path / "export-usd.png")
    img = np.asarray(Image.open(out).convert("RGB")).astype(int)
    w = img.shape[1] // 3
    for k in range(3):
        view = img[:, k * w:(k + 1) * w]
        h, ww = view.shape[:2]
        middle = view[h // 3: 2 * h // 3, ww // 3: 2 * ww // 3]
        background = np.array([0x1e, 0x1e, 0x1e])
        assert (np.abs(middle - background).sum(-1) > 30).mean() > 0.5, k
    if os.environ.get("STUDIO_SCREENSHOTS"):
        import shutil
        from pathlib import Path

        dst = Path(os.environ.get("STUDIO_SCREENSHOTS_DIR", Path(__file__).resolve().parents[2] / "docs" / "img"))
        shutil.copy(out, dst / "export-usd.png")
