"""What artists open: an OBJ + MTL per flash, and the take as one time-sampled USD mesh.

OBJ (Wavefront): ``v`` in rig mm (the rig frame: OpenCV axes, y down — importers that assume y up
show the face upside down; the USD below turns it), ``vt`` the atlas UVs, ``f v/vt`` triangles
counter-clockwise seen from the front, ``mtllib``/``usemtl``; the MTL's ``map_Kd`` is the flash's
clear texture as an 8-bit sRGB PNG (display only: gutters filled from the nearest chart texel,
exposure scaled so the 99th percentile of the face is white; the linear values are in
``textures.exr``).

USD (usd-core, Pixar's OpenUSD): one ``UsdGeomMesh`` under ``/Take`` whose ``points`` carry a time
sample per flash (time code = flash index, ``timeCodesPerSecond`` the strobe's flash rate) and
whose ``primvars:st`` are face-varying with the atlas indices; metersPerUnit 0.001 (mm), up axis Y
with the rig frame turned 180° about x so the face stands upright; a ``UsdPreviewSurface`` whose
diffuse colour is a ``UsdUVTexture`` with one time sample of ``inputs:file`` per flash (the clear
PNG). Opens in usdview (``usdview take.usda``) and Blender (File → Import → Universal Scene
Description; scrub the timeline).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from studio.perfcap.reference import ReferenceMesh
from studio.session.atomic import atomic_path

__all__ = ["write_obj", "display_png", "write_usd", "new_take_stage", "define_face", "define_look", "export_stage"]


def fill_gutters(image: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """``image`` (S, S, C) with invalid texels set from the nearest valid one (a Euclidean
    distance transform's index, scipy.ndimage), so bilinear lookups at chart borders do not bleed."""
    from scipy.ndimage import distance_transform_edt

    if not valid.any():
        return np.zeros_like(image)
    _, (ri, ci) = distance_transform_edt(~valid, return_indices=True)
    return image[ri, ci]


def display_png(path: str | Path, linear: np.ndarray, valid: np.ndarray) -> Path:
    """An 8-bit sRGB PNG of a linear texture (module docstring), written atomically."""
    import cv2

    from studio.core.transfer import tone_curve

    img = fill_gutters(np.nan_to_num(linear, nan=0.0), valid)
    face = linear[valid]
    scale = float(np.percentile(face, 99)) if face.size else 1.0
    code = tone_curve("srgb").encode(np.clip(img / max(scale, 1e-6), 0.0, 1.0))
    bgr = np.round(code[..., ::-1] * 255).astype(np.uint8)
    with atomic_path(path) as tmp:
        ok, buf = cv2.imencode(".png", bgr)
        if not ok:
            raise OSError(f"{path}: PNG encoding failed")
        Path(tmp).write_bytes(buf.tobytes())
    return Path(path)


def write_obj(path: str | Path, ref: ReferenceMesh, vertices: np.ndarray, texture_png: str | None = None,
              comment: str = "") -> Path:
    """``<path>.obj`` (and ``.mtl`` beside it when ``texture_png``, a file name in the same folder)."""
    path = Path(path)
    v = np.asarray(vertices, np.float64)
    lines = [f"# studio perfcap {comment}".rstrip(), "# units mm, rig frame (OpenCV axes: y down)"]
    if texture_png:
        mtl = path.with_suffix(".mtl")
        with atomic_path(mtl) as tmp:
            Path(tmp).write_text(f"newmtl skin\nKa 0 0 0\nKd 1 1 1\nKs 0 0 0\nillum 1\nmap_Kd {texture_png}\n")
        lines += [f"mtllib {mtl.name}", "usemtl skin"]
    body = "\n".join(lines) + "\n"
    vs = "".join(f"v {x:.4f} {y:.4f} {z:.4f}\n" for x, y, z in v)
    vts = "".join(f"vt {a:.6f} {b:.6f}\n" for a, b in np.asarray(ref.uv, np.float64))
    f = np.asarray(ref.faces) + 1
    t = np.asarray(ref.uv_faces) + 1
    fs = "".join(f"f {a}/{ta} {b}/{tb} {c}/{tc}\n" for (a, b, c), (ta, tb, tc) in zip(f.tolist(), t.tolist()))
    with atomic_path(path) as tmp:
        Path(tmp).write_text(body + vs + vts + fs)
    return path


def new_take_stage(flashes, fps: float, take: str = ""):
    """An in-memory stage in mm, y up, time codes = flash indices at ``fps``, with the ``/Take``
    root (the rig frame turned 180° about x, module docstring) as its default prim."""
    from pxr import Usd, UsdGeom

    stage = Usd.Stage.CreateInMemory()
    UsdGeom.SetStageMetersPerUnit(stage, 0.001)
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y)
    flashes = sorted(flashes)
    stage.SetStartTimeCode(flashes[0])
    stage.SetEndTimeCode(flashes[-1])
    stage.SetTimeCodesPerSecond(float(fps))
    root = UsdGeom.Xform.Define(stage, "/Take")
    stage.SetDefaultPrim(root.GetPrim())
    root.AddRotateXOp().Set(180.0)  # rig y down → USD y up
    if take:
        root.GetPrim().SetCustomDataByKey("studio:take", take)
    return stage


def define_face(stage, ref: ReferenceMesh, frames: dict[int, np.ndarray], path: str = "/Take/Face"):
    """The time-sampled ``UsdGeomMesh`` (points and extent per flash, face-varying ``primvars:st``)."""
    from pxr import Gf, Sdf, Usd, UsdGeom, Vt

    mesh = UsdGeom.Mesh.Define(stage, path)
    mesh.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
    mesh.CreateFaceVertexCountsAttr(Vt.IntArray([3] * len(ref.faces)))
    mesh.CreateFaceVertexIndicesAttr(Vt.IntArray(np.asarray(ref.faces, np.int32).ravel().tolist()))
    mesh.CreateOrientationAttr(UsdGeom.Tokens.rightHanded)
    pts, ext = mesh.CreatePointsAttr(), mesh.CreateExtentAttr()
    for f in sorted(frames):
        v = np.asarray(frames[f], np.float32)
        pts.Set(Vt.Vec3fArray.FromNumpy(v), Usd.TimeCode(f))
        ext.Set(Vt.Vec3fArray([Gf.Vec3f(*map(float, v.min(0))), Gf.Vec3f(*map(float, v.max(0)))]), Usd.TimeCode(f))
    st = UsdGeom.PrimvarsAPI(mesh).CreatePrimvar("st", Sdf.ValueTypeNames.TexCoord2fArray, UsdGeom.Tokens.faceVarying)
    st.Set(Vt.Vec2fArray.FromNumpy(np.asarray(ref.uv, np.float32)))
    st.SetIndices(Vt.IntArray(np.asarray(ref.uv_faces, np.int32).ravel().tolist()))
    return mesh


def export_stage(stage, path: str | Path) -> Path:
    """Write ``stage``'s root layer to ``path`` atomically (the format from the suffix: .usda
    text, .usdc binary crate, .usd crate)."""
    path = Path(path)
    with atomic_path(path) as tmp:  # the temporary name keeps the suffix: USD picks the format from it
        if not stage.GetRootLayer().Export(str(tmp)):
            raise OSError(f"{path}: USD export failed")
    return path


def define_look(stage, path: str, files: dict[int, str], *, texture: str = "Texture", scale: float = 1.0,
                bias: float = 0.0, colour_space: str = "auto", roughness: float = 0.6):
    """A ``UsdShade.Material`` at ``path``: a ``UsdPreviewSurface`` whose diffuse colour is a
    ``UsdUVTexture`` (``<path>/<texture>``) read at ``primvars:st``, with one time sample of
    ``inputs:file`` per flash (``files`` flash → asset path, relative to the layer). The texture's
    value v is shown as ``scale · v + bias`` (UsdUVTexture's own scale/bias: a map's range onto
    [0, 1]); ``colour_space`` its ``sourceColorSpace`` (``raw`` for linear data)."""
    from pxr import Gf, Sdf, Usd, UsdShade

    mat = UsdShade.Material.Define(stage, path)
    shader = UsdShade.Shader.Define(stage, f"{path}/Surface")
    shader.CreateIdAttr("UsdPreviewSurface")
    reader = UsdShade.Shader.Define(stage, f"{path}/st")
    reader.CreateIdAttr("UsdPrimvarReader_float2")
    reader.CreateInput("varname", Sdf.ValueTypeNames.Token).Set("st")
    tex = UsdShade.Shader.Define(stage, f"{path}/{texture}")
    tex.CreateIdAttr("UsdUVTexture")
    file_in = tex.CreateInput("file", Sdf.ValueTypeNames.Asset)
    for f in sorted(files):
        file_in.Set(Sdf.AssetPath(files[f]), Usd.TimeCode(f))
    tex.CreateInput("st", Sdf.ValueTypeNames.Float2).ConnectToSource(reader.ConnectableAPI(), "result")
    tex.CreateInput("sourceColorSpace", Sdf.ValueTypeNames.Token).Set(colour_space)
    tex.CreateInput("wrapS", Sdf.ValueTypeNames.Token).Set("clamp")
    tex.CreateInput("wrapT", Sdf.ValueTypeNames.Token).Set("clamp")
    if scale != 1.0 or bias != 0.0:
        tex.CreateInput("scale", Sdf.ValueTypeNames.Float4).Set(Gf.Vec4f(scale, scale, scale, 1.0))
        tex.CreateInput("bias", Sdf.ValueTypeNames.Float4).Set(Gf.Vec4f(bias, bias, bias, 0.0))
    tex.CreateOutput("rgb", Sdf.ValueTypeNames.Float3)
    shader.CreateInput("diffuseColor", Sdf.ValueTypeNames.Color3f).ConnectToSource(tex.ConnectableAPI(), "rgb")
    shader.CreateInput("roughness", Sdf.ValueTypeNames.Float).Set(float(roughness))
    mat.CreateSurfaceOutput().ConnectToSource(shader.ConnectableAPI(), "surface")
    return mat


def write_usd(path: str | Path, ref: ReferenceMesh, frames: dict[int, np.ndarray], *, fps: float,
              textures: dict[int, str] | None = None, take: str = "") -> Path:
    """The take as a time-sampled mesh (module docstring). ``frames`` flash → (N, 3) vertices mm;
    ``textures`` flash → texture path relative to the USD file. Written atomically (the stage is
    exported to a temporary file, then renamed)."""
    from pxr import UsdShade

    flashes = sorted(frames)
    stage = new_take_stage(flashes, fps, take)
    mesh = define_face(stage, ref, frames)
    if textures:
        mat = define_look(stage, "/Take/Skin", textures, texture="Clear")
        UsdShade.MaterialBindingAPI.Apply(mesh.GetPrim()).Bind(mat)
    return export_stage(stage, path)
