"""Performance capture of a session's take as one engine step, in stages per flash:
track → two textures → chromophore maps → exports; then the take's USD and its summary.

``perfcap_session(ctx, session, take)`` reads the take's meshes (``reconstruction/<take>/``, the
manifest's ``flash-mesh`` artifacts), the calibrated cameras and each flash's linear images
(:class:`studio.reconstruct.sources.SessionSource`) and each pair's six-primary model
(:func:`studio.calibration.pipeline.pair_model`, supervisor acceptance not required: a first pass
before review). The reference mesh (:mod:`studio.perfcap.reference`) and the reference maps (melanin
held for the temporal inversion, the hemoglobin Δ is measured against) come from the reference take
(default ``neutral``) and are made once per session, on first need, whichever take is processed
first. Files (:mod:`studio.perfcap.artifacts`) are written atomically and recorded as artifacts
flash by flash: cancelling (``ctx.progress`` raises ``Cancelled`` between stages) keeps every
flash already done. Returns the take's summary (also ``perfcap/<take>/summary.json``).

Bad input: no reference take, a reference take without a usable mesh, a take without meshes — a
``ValueError`` naming it and what to run; a pair without radiometric calibration — named in
``problems``, its texels get no maps; a flash whose mesh is missing or whose tracking finds too
little of the surface (< ``min_matched``) — flagged in its entry, the tracker re-anchored at the
reference (the next flash starts from the reference again).
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from studio.perfcap.artifacts import (FOLDER, MAPS_KIND, MESH_KIND, REFERENCE_KIND, SUMMARY_KIND, TEXTURES_KIND,
                                      USD_KIND, flash_dir, reference_path)
from studio.perfcap.flow import FlowParams
from studio.perfcap.track import TrackParams
from studio.perfcap.texture import TextureParams
from studio.session.atomic import write_json_atomic

__all__ = ["PerfcapParams", "perfcap_session"]

TEXTURE_UNITS = "linear white-balanced camera values (white diffuser = 1), studio.core.primaries convention"


@dataclass(frozen=True)
class PerfcapParams:
    reference_take: str = "neutral"
    atlas_size: int = 512
    hole_radius_mm: float = 12.0
    min_matched: float = 0.5          # share of vertices that must be tracked (flow) / find the surface (normal)
    tracker: str = "flow"             # "flow": optical flow + anchors (studio.perfcap.flow); "normal": projection
    noise: float = 0.01               # per-channel pixel noise σ for the maps' uncertainty (decoded camcorder frames)
    track: TrackParams = field(default_factory=TrackParams)
    flow: FlowParams = field(default_factory=FlowParams)
    texture: TextureParams = field(default_factory=TextureParams)

    def to_dict(self) -> dict:
        return asdict(self)


def _meshes(manifest, take: str) -> dict[int, str]:
    from studio.reconstruct.artifacts import flash_artifacts

    return {f: v["mesh"] for f, v in flash_artifacts(manifest, take).get(take, {}).items()}


class _Context:
    """What every flash needs, loaded once per run: session, source, cameras, reference, atlas, models."""

    def __init__(self, ctx, session, params: PerfcapParams):
        from studio.calibration.pipeline import pair_model
        from studio.perfcap.atlas import rasterize_atlas
        from studio.reconstruct.sources import SessionSource

        self.s, self.p = session, params
        self.out = session.path(FOLDER)
        self.source = SessionSource(session)
        self.cameras, self.problems = self.source.cameras()
        self.ref = self._reference(ctx)
        self.sampler = rasterize_atlas(self.ref)
        self.models = {}
        for k in sorted(session.manifest.rig.pairs()):
            try:
                self.models[int(k)] = pair_model(session, int(k), require_accepted=False)
            except (FileNotFoundError, KeyError, ValueError) as exc:
                self.problems.append(f"pair {k}: no six-primary model ({exc}); run: studio calibrate radiometric "
                                     f"{session.root}")

    def rel(self, path) -> str:
        return Path(path).resolve().relative_to(Path(self.s.root).resolve()).as_posix()

    def _reference(self, ctx):
        from studio.perfcap.reference import ReferenceError, build_reference, load_reference, save_reference
        from studio.reconstruct.ply import PlyError, read_flash_ply
        from studio.session import Artifact

        path = reference_path(self.out)
        if path.is_file():
            return load_reference(path)
        take = self.p.reference_take
        if take not in [t.name for t in self.s.manifest.takes]:
            raise ValueError(f"the session has no reference take {take!r} (takes: "
                             f"{', '.join(t.name for t in self.s.manifest.takes) or 'none'}); record a neutral take "
                             "or name one with --reference-take")
        meshes = _meshes(self.s.manifest, take)
        if not meshes:
            raise ValueError(f"reference take {take!r} has no mesh; run: studio run {self.s.root} --until reconstruct")
        centres = np.array([c.centre for c in self.cameras.values()])
        errors = []
        for f, rel in meshes.items():
            ctx.progress(0.0, f"reference mesh from {take} flash {f}")
            try:
                ref = build_reference(read_flash_ply(self.s.path(rel)), centres, hole_radius_mm=self.p.hole_radius_mm,
                                      atlas_size=self.p.atlas_size)
            except (ReferenceError, PlyError, OSError) as exc:
                errors.append(str(exc))
                continue
            save_reference(path, ref)
            self.s.add_artifact(Artifact("perfcap-reference", REFERENCE_KIND, self.rel(path), step="perfcap",
                                         params={"take": take, "flash": f} | ref.meta))
            return ref
        raise ValueError(f"reference take {take!r}: no flash gave a usable reference mesh: {'; '.join(errors[:3])}")

    def images(self, take: str, flash: int, problems: list[str]) -> dict[str, np.ndarray]:
        from studio.reconstruct.sources import SourceError

        out = {}
        for cid in self.cameras:
            try:
                out[cid] = self.source.image(take, flash, cid)
            except SourceError as exc:
                problems.append(str(exc))
        return out

    def textures(self, take: str, flash: int, vertices: np.ndarray, problems: list[str],
                 images: dict[str, np.ndarray] | None = None, previous: np.ndarray | None = None):
        from studio.perfcap.texture import texture_flash

        if images is None:
            images = self.images(take, flash, problems)
        return texture_flash(self.sampler, vertices, self.cameras, images, self.p.texture, previous=previous)

    def tracker(self):
        """The configured tracker, with the reference flash's frames for the flow's anchors."""
        if self.p.tracker == "normal":
            from studio.perfcap.track import Tracker

            return Tracker(self.ref.n_vertices, self.ref.faces, self.p.track)
        if self.p.tracker != "flow":
            raise ValueError(f"unknown tracker {self.p.tracker!r}; one of: flow, normal")
        from studio.perfcap.flow import FlowTracker

        problems: list[str] = []
        ref_images = self.images(self.ref.take, self.ref.flash, problems)
        if not ref_images:
            raise ValueError(f"the reference flash ({self.ref.take} flash {self.ref.flash}) has no readable frame: "
                             + "; ".join(problems[:3]))
        self.problems.extend(f"reference frames: {pr}" for pr in problems)
        return FlowTracker(self.ref.faces, self.cameras, self.ref.vertices, ref_images, self.p.flow)

    def reference_maps(self, ctx) -> dict[str, np.ndarray]:
        """Melanin (six mode) and hemoglobin (temporal, melanin held) of the reference flash."""
        from studio.core.images import read_image, write_maps
        from studio.perfcap.maps import invert_textures

        folder = self.out / "reference-maps"
        if (folder / "melanin.exr").is_file() and (folder / "hemoglobin.exr").is_file():
            return {n: read_image(folder / f"{n}.exr").pixels[..., 0] for n in ("melanin", "hemoglobin")}
        ctx.progress(0.0, "reference maps (six-primary inversion of the reference flash)")
        tex = self.textures(self.ref.take, self.ref.flash, self.ref.vertices, [])
        six = invert_textures(tex.six(), tex.contribution, self.models, "six", noise=self.p.noise)
        temporal = invert_textures(tex.six(), tex.contribution, self.models, "temporal", six["melanin"], noise=self.p.noise)
        maps = {"melanin": six["melanin"], "hemoglobin": temporal["hemoglobin"]}
        write_maps(folder, maps, provenance={"take": self.ref.take, "flash": self.ref.flash,
                                             "melanin": "six mode", "hemoglobin": "temporal mode, melanin held"})
        return maps


def _write_textures(path: Path, tex) -> Path:
    from studio.core.images import write_image

    chans = [tex.clear, tex.filtered, tex.contribution[..., None].astype(np.float32), tex.score[..., None],
             tex.valid[..., None].astype(np.float32)]
    names = ["R", "G", "B", "Rf", "Gf", "Bf", "contribution", "score", "valid"]
    attrs = {"studio_units": TEXTURE_UNITS,
             "studio_contribution": "stereo pair index of the texel's cameras, -1 none",
             "studio_score": "cos of the contributing pair's worse view angle",
             "studio_pairs": str({k: list(v) for k, v in tex.pair_cameras.items()})}
    if tex.noise is not None:
        chans.append(tex.noise)
        names += ["noise_R", "noise_G", "noise_B", "noise_Rf", "noise_Gf", "noise_Bf"]
        attrs["studio_noise"] = ("1 sigma sensor noise of the contributing pair's own samples, linear units "
                                 "(Poisson-Gaussian model per camera from its frame, studio.perfcap.noise)")
    return write_image(path, np.concatenate(chans, axis=-1), channel_names=names, attributes=attrs)


def perfcap_session(ctx, session, take: str, params: PerfcapParams | None = None) -> dict:
    """Engine step (module docstring). ``session`` a :class:`studio.session.Session` or its folder."""
    from studio.core.images import write_maps
    from studio.engine.progress import as_progress
    from studio.perfcap.export import display_png, write_obj, write_usd
    from studio.perfcap.maps import delta_maps, invert_textures
    from studio.reconstruct.ply import PlyError, read_flash_ply
    from studio.session import Artifact, Session

    ctx = as_progress(ctx)
    p = params or PerfcapParams()
    s = session if isinstance(session, Session) else Session.open(session, check_files=False)
    if take not in [t.name for t in s.manifest.takes]:
        raise KeyError(f"the session has no take {take!r} (takes: {', '.join(t.name for t in s.manifest.takes)})")
    meshes = _meshes(s.manifest, take)
    if not meshes:
        raise ValueError(f"take {take!r} has no mesh; run: studio run {s.root} --until reconstruct")
    t0 = time.perf_counter()
    c = _Context(ctx.subrange(0.0, 0.05), s, p)
    try:
        ref_maps = c.reference_maps(ctx.subrange(0.05, 0.1))
        setup_seconds = time.perf_counter() - t0   # the reference mesh and maps when made in this run
        tracker = c.tracker()
        flow = p.tracker == "flow"
        flashes = sorted(meshes)
        frames, pngs, entries = {}, {}, []
        prev = c.ref.vertices
        prev_images = None     # flow: the last tracked flash's frames (None: register to the reference)
        prev_contribution = None   # the last flash's contributing pair per texel (texture hysteresis)
        for i, f in enumerate(flashes):
            sub = ctx.subrange(0.1 + 0.85 * i / len(flashes), 0.1 + 0.85 * (i + 1) / len(flashes))
            tf = time.perf_counter()
            problems: list[str] = []
            entry: dict = {"flash": f, "problems": problems}
            entries.append(entry)
            sub.progress(0.0, f"{take}: flash {f} ({i + 1}/{len(flashes)}): tracking")
            try:
                mesh = read_flash_ply(s.path(meshes[f]))
            except (PlyError, OSError) as exc:
                problems.append(f"mesh unreadable ({exc}); flash skipped, tracking re-anchored at the reference")
                prev, prev_images = c.ref.vertices, None
                continue
            images = c.images(take, f, problems)
            if flow:
                tr = tracker.track(None if prev_images is None else prev, prev_images, images, mesh)
            else:
                tr = tracker.track(prev, mesh)
            stage = {"track": time.perf_counter() - tf}
            entry["tracking"] = tr.summary()
            if tr.matched.mean() < p.min_matched:
                what = "the vertices (flow)" if flow else "the surface"
                problems.append(f"tracking found only {tr.matched.mean():.0%} of {what}; flash flagged, "
                                "the next flash re-anchored at the reference")
                entry["flagged"] = True
                prev, prev_images = c.ref.vertices, None
            else:
                prev, prev_images = tr.vertices, images
            frames[f] = tr.vertices
            sub.progress(0.3, f"{take}: flash {f}: textures")
            tex = c.textures(take, f, tr.vertices, problems, images, prev_contribution)
            prev_contribution = tex.contribution
            stage["textures"] = time.perf_counter() - tf - sum(stage.values())
            entry["textures"] = tex.summary()
            sub.progress(0.6, f"{take}: flash {f}: chromophore maps")
            maps = invert_textures(tex.six(), tex.contribution, c.models, "temporal", ref_maps["melanin"], noise=p.noise)
            maps |= delta_maps(maps, ref_maps["hemoglobin"])
            stage["maps"] = time.perf_counter() - tf - sum(stage.values())
            sub.progress(0.85, f"{take}: flash {f}: writing")
            d = flash_dir(c.out, take, f)
            tpath = _write_textures(d / "textures.exr", tex)
            png = display_png(d / "clear.png", tex.clear, tex.valid)
            obj = write_obj(d / "mesh.obj", c.ref, tr.vertices, png.name, comment=f"take {take} flash {f}")
            write_maps(d / "maps", maps, provenance={"take": take, "flash": f, "mode": "temporal",
                                                     "reference": {"take": c.ref.take, "flash": c.ref.flash}})
            pngs[f] = png
            ok = np.isfinite(maps["hemoglobin"])
            rel = maps["relative_change"][ok & np.isfinite(maps["relative_change"])]
            entry["maps"] = {"texels": int(ok.sum()),
                             "hemoglobin_median": float(np.median(maps["hemoglobin"][ok])) if ok.any() else None,
                             "relative_change_median": float(np.median(rel)) if rel.size else None}
            entry["seconds"] = time.perf_counter() - tf
            entry["stage_seconds"] = stage | {"files": entry["seconds"] - sum(stage.values())}
            common = {"take": take, "flash": f}
            s.add_artifact(Artifact(f"perfcap-mesh-{take}-{f:04d}", MESH_KIND, c.rel(obj), step="perfcap",
                                    params=common | {"vertices": c.ref.n_vertices, "matched": tr.matched.mean().item()}))
            s.add_artifact(Artifact(f"perfcap-textures-{take}-{f:04d}", TEXTURES_KIND, c.rel(tpath), step="perfcap",
                                    params=common | {"valid_texels": entry["textures"]["valid_texels"]}))
            s.add_artifact(Artifact(f"perfcap-maps-{take}-{f:04d}", MAPS_KIND, c.rel(d / "maps" / "maps.json"),
                                    step="perfcap", params=common | entry["maps"]))
        if not frames:
            raise ValueError(f"take {take!r}: no flash could be processed: "
                             + "; ".join(pr for e in entries for pr in e["problems"])[:400])
        ctx.progress(0.96, f"{take}: USD")
        order = sorted(frames)
        np.save(c.out / take / "vertices.npy", np.stack([frames[f] for f in order]).astype(np.float32))
        usd_dir = c.out / take
        usd = write_usd(usd_dir / f"{take}.usda", c.ref, frames, fps=float(s.manifest.rig.frame_rate),
                        textures={f: Path(pngs[f]).relative_to(usd_dir).as_posix() for f in pngs}, take=take)
        summary = {"take": take, "flashes": entries, "vertex_flashes": order, "reference": {"take": c.ref.take, "flash": c.ref.flash,
                   **c.ref.meta}, "problems": list(c.problems), "params": p.to_dict(),
                   "seconds": time.perf_counter() - t0, "setup_seconds": setup_seconds, "usd": c.rel(usd)}
        write_json_atomic(c.out / take / "summary.json", summary)
        s.add_artifact(Artifact(f"perfcap-usd-{take}", USD_KIND, c.rel(usd), step="perfcap",
                                params={"take": take, "flashes": len(frames)}))
        s.add_artifact(Artifact(f"perfcap-{take}", SUMMARY_KIND, c.rel(c.out / take / "summary.json"), step="perfcap",
                                params={"take": take, "flashes": len(frames),
                                        "flagged": sum(bool(e.get("flagged")) for e in entries),
                                        "problems": sum(len(e["problems"]) for e in entries)}))
        ctx.progress(1.0, f"{take}: {len(frames)} flashes processed")
        return summary
    finally:
        c.source.close()
