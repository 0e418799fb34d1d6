"""``studio export``: a processed take as one USD scene an artist opens, with its textures, maps,
meshes and the rig's cameras — an engine step (progress, cancel) that the CLI and the GUI's export
dialog both run.

Reads what ``studio perfcap`` made (:mod:`studio.perfcap.artifacts`: the reference mesh, the
take's ``vertices.npy`` and ``summary.json``, each flash's ``textures.exr`` and ``maps/``) and the
geometric calibration (:func:`studio.calibration.geometric.store.load_rig_geometry`). Writes, for
``--usd DIR/NAME.usdc`` (``.usda`` text, ``.usdc``/``.usd`` binary):

    NAME.usdc                         the scene (below)
    NAME_files/clear/clear.NNNN.exr   per flash: the clear camera texture, linear R G B + A (validity)
    NAME_files/filtered/…             the filtered cameras' texture, the same layout
    NAME_files/<map>/<map>.NNNN.exr   per flash and map (hemoglobin, melanin, delta_hemoglobin,
                                      relative_change, uncertainty): one channel Y, float32, units
                                      in the header (``studio_units``), texels off the face filled
                                      from the nearest face texel (``studio_gutters``) so that
                                      filtering at chart borders does not bleed NaN
    NAME_files/obj/face.NNNN.obj      per flash (``obj``): OBJ + MTL + sRGB PNG, rig mm
    NAME_files/ply/face.NNNN.ply      per flash (``ply``): binary PLY, one vertex per UV corner
                                      (``u v`` per vertex, as Blender and MeshLab read them)

NNNN is the flash index = the USD time code, so the folders are image sequences as Blender's
Image Texture node reads them ("Image Sequence", offset = the first flash).

The scene (mm, y up, ``timeCodesPerSecond`` = the strobe's flash rate): ``/Take/Face`` the
time-sampled ``UsdGeomMesh`` with face-varying ``primvars:st``
(:func:`studio.perfcap.export.define_face`); one ``UsdShade.Material`` per look under
``/Take/Looks`` (``UsdPreviewSurface`` ← ``UsdUVTexture`` whose ``inputs:file`` has a time sample
per flash, :func:`studio.perfcap.export.define_look`; maps shown through the texture's
scale/bias over their range, recorded as ``studio:range`` on the material); the look bound to
the face chosen by the variant set ``look`` on ``/Take/Face`` (``clear`` by default); the rig's
cameras under ``/Take/Rig`` (:mod:`studio.perfcap.usd_rig`).

Every file is written atomically; the USD last, so a cancelled export leaves no scene pointing
at missing files. The outputs are recorded as session artifacts (kind ``perfcap-export``): the
scene itself when it lies inside the session, and always an export record
``exports/<take>/<NAME>.export.json`` (inside the session) listing where everything went — a
manifest path cannot point outside its session.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from studio.perfcap.artifacts import FOLDER, flash_dir, reference_path
from studio.session.atomic import write_json_atomic

__all__ = ["EXPORT_KIND", "EXPORT_MAPS", "ExportOptions", "ExportError", "exportable_takes", "default_usd_path",
           "export_take"]

EXPORT_KIND = "perfcap-export"
#: the maps exported per flash (names of :data:`studio.core.images.MAP_UNITS`)
EXPORT_MAPS = ("hemoglobin", "melanin", "delta_hemoglobin", "relative_change", "uncertainty")
#: maps shown symmetric about 0 (grey = no change)
_SIGNED = {"delta_hemoglobin", "relative_change"}
_LOOK_NAMES = {"clear": "Clear", "filtered": "Filtered", "hemoglobin": "Hemoglobin", "melanin": "Melanin",
               "delta_hemoglobin": "DeltaHemoglobin", "relative_change": "RelativeChange",
               "uncertainty": "Uncertainty"}


class ExportError(ValueError):
    """A take that cannot be exported (names it and what to run)."""


@dataclass(frozen=True)
class ExportOptions:
    """What to write besides the scene: ``obj``/``ply`` meshes per flash, ``maps`` (names from
    :data:`EXPORT_MAPS`), ``cameras`` (the rig as UsdGeomCamera; needs the geometric calibration)."""

    obj: bool = True
    ply: bool = True
    maps: tuple[str, ...] = EXPORT_MAPS
    cameras: bool = True

    def __post_init__(self):
        unknown = [m for m in self.maps if m not in EXPORT_MAPS]
        if unknown:
            raise ValueError(f"unknown map(s) {unknown}; exportable: {', '.join(EXPORT_MAPS)}")


def exportable_takes(session) -> list[str]:
    """Takes with a finished performance capture (their ``perfcap/<take>/summary.json``)."""
    root = Path(session.root) / FOLDER
    return [t.name for t in session.manifest.takes if (root / t.name / "summary.json").is_file()]


def default_usd_path(session, take: str) -> Path:
    return Path(session.root) / "exports" / take / f"{take}.usdc"


def _check_usd_path(path: Path) -> Path:
    if path.suffix.lower() not in (".usd", ".usda", ".usdc"):
        raise ExportError(f"{path}: a USD file must end in .usdc (binary), .usda (text) or .usd")
    if path.exists() and path.is_dir():
        raise ExportError(f"{path}: is a folder; give a file name such as {path / 'take.usdc'}")
    return path


def _fill(image: np.ndarray, valid: np.ndarray) -> np.ndarray:
    from studio.perfcap.export import fill_gutters

    return fill_gutters(np.nan_to_num(image, nan=0.0), valid)


def _display_range(name: str, values: list[np.ndarray]) -> tuple[float, float]:
    """The range a map is shown over: its 1st–99th percentile over the take's face texels (signed
    maps symmetric about 0, so 0.5 grey is no change)."""
    finite = np.concatenate([v[np.isfinite(v)] for v in values]) if values else np.zeros(0)
    if finite.size == 0:
        return (0.0, 1.0)
    if name in _SIGNED:
        m = float(np.percentile(np.abs(finite), 99)) or 1e-6
        return (-m, m)
    lo, hi = (float(x) for x in np.percentile(finite, [1, 99]))
    return (lo, hi if hi > lo else lo + 1e-6)


def _write_ply(path: Path, ref, vertices: np.ndarray, take: str, flash: int) -> Path:
    """Binary PLY with one vertex per UV corner (the atlas splits vertices at chart borders)."""
    from studio.reconstruct.ply import _write  # the one binary-PLY writer (header comments, atomic)

    v = np.asarray(vertices, np.float32)[ref.uv_vertex]
    cols = {"x": v[:, 0], "y": v[:, 1], "z": v[:, 2], "u": ref.uv[:, 0], "v": ref.uv[:, 1]}
    layout = [("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("u", "<f4"), ("v", "<f4")]
    return _write(path, "studio-perfcap-export 1", take, flash, {"atlas_size": int(ref.atlas_size)}, "rig", layout,
                  cols, np.asarray(ref.uv_faces, np.int32))


def _record(session, files: Path, take: str, usd: Path, written: dict, summary: dict):
    """Artifacts: the scene when inside the session, and the export record (module docstring)."""
    from studio.session import Artifact

    root = Path(session.root).resolve()
    record = root / "exports" / take / f"{usd.stem}.export.json"
    write_json_atomic(record, summary | {"files": {k: [str(p) for p in v] for k, v in written.items()}})
    session.add_artifact(Artifact(f"perfcap-export-{take}-{usd.stem}", EXPORT_KIND,
                                  record.relative_to(root).as_posix(), step="export",
                                  params={"take": take, "usd": str(usd), "flashes": summary["flashes"]}))
    try:
        rel = usd.resolve().relative_to(root).as_posix()
    except ValueError:
        return record
    session.add_artifact(Artifact(f"perfcap-export-{take}-{usd.stem}-usd", EXPORT_KIND, rel, step="export",
                                  params={"take": take, "format": usd.suffix.lstrip("."), "files": str(files)}))
    return record


def export_take(ctx, session, take: str, usd_path: str | Path | None = None,
                options: ExportOptions | None = None) -> dict:
    """Engine step (module docstring). Returns the summary (also in the export record)."""
    from pxr import Gf, UsdShade

    from studio.core.images import MAP_UNITS, write_image
    from studio.engine.progress import as_progress
    from studio.perfcap.export import define_face, define_look, display_png, export_stage, new_take_stage, write_obj
    from studio.perfcap.reference import load_reference
    from studio.session import Session
    from studio.session.exr import read_exr

    ctx = as_progress(ctx)
    opt = options or ExportOptions()
    s = session if isinstance(session, Session) else Session.open(session, check_files=False)
    t0 = time.perf_counter()
    if take not in [t.name for t in s.manifest.takes]:
        raise ExportError(f"the session has no take {take!r} (takes: {', '.join(t.name for t in s.manifest.takes)})")
    out = s.path(FOLDER)
    summary_path = out / take / "summary.json"
    if not summary_path.is_file():
        raise ExportError(f"take {take!r} has no performance capture; run: studio perfcap {s.root} --take {take}")
    usd = _check_usd_path((Path(usd_path).expanduser() if usd_path else default_usd_path(s, take)).resolve())
    perf = json.loads(summary_path.read_text())
    flashes = [int(f) for f in perf["vertex_flashes"]]
    verts = np.load(out / take / "vertices.npy", allow_pickle=False)
    if verts.shape[0] != len(flashes):
        raise ExportError(f"{out / take / 'vertices.npy'}: {verts.shape[0]} meshes for {len(flashes)} flashes; "
                          f"run studio perfcap {s.root} --take {take} again")
    ref = load_reference(reference_path(out))
    cameras = {}
    if opt.cameras:
        from studio.calibration.geometric.store import load_rig_geometry

        try:
            cameras = load_rig_geometry(s)
        except FileNotFoundError as exc:
            raise ExportError(f"{exc} (or export without cameras)") from None
    files = usd.with_name(f"{usd.stem}_files")
    written: dict[str, list[Path]] = {}
    looks: dict[str, dict[int, str]] = {}
    map_values: dict[str, list[np.ndarray]] = {m: [] for m in opt.maps}

    def put(kind: str, path: Path):
        written.setdefault(kind, []).append(path)
        looks.setdefault(kind, {})
        return path

    for i, f in enumerate(flashes):
        ctx.progress(0.9 * i / len(flashes), f"{take}: flash {f} ({i + 1}/{len(flashes)}): textures and maps")
        d = flash_dir(out, take, f)
        tex = read_exr(d / "textures.exr")
        valid = tex["valid"] > 0.5
        alpha = valid.astype(np.float32)[..., None]
        tag = f"{f:04d}"
        for kind, chans in (("clear", ("R", "G", "B")), ("filtered", ("Rf", "Gf", "Bf"))):
            rgb = _fill(np.stack([tex[c] for c in chans], axis=-1), valid)
            p = put(kind, write_image(files / kind / f"{kind}.{tag}.exr", np.concatenate([rgb, alpha], axis=-1),
                                      channel_names=["R", "G", "B", "A"],
                                      attributes={"studio_units": "linear white-balanced camera values (white diffuser = 1)",
                                                  "studio_texture": f"{kind} cameras, take {take} flash {f}",
                                                  "studio_alpha": "1 where a camera pair saw the texel"}))
            looks[kind][f] = p.relative_to(usd.parent).as_posix()
        for m in opt.maps:
            mp = d / "maps" / f"{m}.exr"
            if not mp.is_file():
                raise ExportError(f"{mp}: missing; run studio perfcap {s.root} --take {take} again")
            a = read_exr(mp)["Y"]
            map_values[m].append(a[valid])
            ok = valid & np.isfinite(a)
            p = put(m, write_image(files / m / f"{m}.{tag}.exr", _fill(a[..., None], ok), channel_names=["Y"],
                                   attributes={"studio_map": m, "studio_units": MAP_UNITS.get(m, ""),
                                               "studio_take": take, "studio_flash": str(f),
                                               "studio_gutters": "texels off the face filled from the nearest face texel; "
                                                                 "the face is A > 0.5 of clear/clear.NNNN.exr"}))
            looks[m][f] = p.relative_to(usd.parent).as_posix()
        if opt.obj:
            png = display_png(files / "obj" / f"face.{tag}.png", np.stack([tex[c] for c in "RGB"], -1), valid)
            written.setdefault("obj", []).append(
                write_obj(files / "obj" / f"face.{tag}.obj", ref, verts[i], png.name, comment=f"take {take} flash {f}"))
        if opt.ply:
            written.setdefault("ply", []).append(_write_ply(files / "ply" / f"face.{tag}.ply", ref, verts[i], take, f))
    ctx.progress(0.9, f"{take}: USD scene")
    stage = new_take_stage(flashes, float(s.manifest.rig.frame_rate), take)
    face = define_face(stage, ref, {f: verts[i] for i, f in enumerate(flashes)})
    ranges = {}
    mats = {}
    for kind, by_flash in looks.items():
        name = _LOOK_NAMES[kind]
        if kind in ("clear", "filtered"):
            mats[kind] = define_look(stage, f"/Take/Looks/{name}", by_flash, texture=name, colour_space="raw")
            continue
        lo, hi = ranges[kind] = _display_range(kind, map_values[kind])
        mats[kind] = define_look(stage, f"/Take/Looks/{name}", by_flash, texture=name, scale=1.0 / (hi - lo),
                                 bias=-lo / (hi - lo), colour_space="raw")
        mats[kind].GetPrim().SetCustomDataByKey("studio:range", Gf.Vec2d(lo, hi))
        mats[kind].GetPrim().SetCustomDataByKey("studio:units", MAP_UNITS.get(kind, ""))
    prim = face.GetPrim()
    vset = prim.GetVariantSets().AddVariantSet("look")
    for kind, mat in mats.items():
        vset.AddVariant(kind)
        vset.SetVariantSelection(kind)
        with vset.GetVariantEditContext():
            UsdShade.MaterialBindingAPI.Apply(prim).Bind(mat)
    vset.SetVariantSelection("clear")
    rig = {}
    if cameras:
        from studio.perfcap.usd_rig import define_rig

        rig = define_rig(stage, cameras)
    stage.GetRootLayer().documentation = (f"studio export: take {take}, flashes {flashes[0]}–{flashes[-1]}; "
                                          "mm, y up; variant set 'look' on /Take/Face picks the bound texture or map")
    prim.SetCustomDataByKey("studio:reference", {"take": ref.take, "flash": int(ref.flash)})
    export_stage(stage, usd)
    written["usd"] = [usd]
    summary = {"take": take, "usd": str(usd), "files": str(files), "flashes": len(flashes),
               "time_codes": [flashes[0], flashes[-1]], "fps": float(s.manifest.rig.frame_rate),
               "looks": sorted(mats), "map_ranges": ranges, "cameras": rig, "options": asdict(opt),
               "vertices": int(ref.n_vertices), "triangles": int(len(ref.faces)),
               "seconds": round(time.perf_counter() - t0, 2)}
    ctx.progress(0.97, f"{take}: recording the export in the session")
    summary["record"] = str(_record(s, files, take, usd, written, summary))
    ctx.progress(1.0, f"{take}: exported {len(flashes)} flashes to {usd}")
    return summary
