"""A complete virtual shoot: a synthetic capture session and its ground truth.

:func:`synthesize` is an engine job (``fn(ctx, ...)``, see :mod:`studio.engine.jobs`): it reports
progress, honours cancel between flashes, and writes into a temporary folder that is renamed into
place only when everything is written — a cancelled or crashed run leaves no half session.

The shoot, in order, as on a real stage (thesis §4.2, §5.4–5.5): the rig is connected and the
LEDs set to strobe at the frame rate; both colour charts are filmed by all eight cameras; the
ChArUco board is swept in front of each stereo pair, then held at the face for all eight (the
rig-wide sweep that links the pairs); the multispectral camera images both charts
(33 bands × 3 exposures); then the takes — neutral first, then the expressions — each a REC
START, a dark lead-in, the strobe's flashes, a dark tail, REC STOP (the dark ends are what strobe
synchronisation measures: :meth:`studio.synth.rig_script.VirtualHost.record`), logged by the rig log.

Output (``out``)::

    out/session/   the capture session (studio.session format) — what the pipeline reads
    out/truth/     the ground truth (studio.synth.truth format) — what tests measure against
"""

from __future__ import annotations

import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path


from studio import __version__
from studio.core import library
from studio.engine.progress import as_progress
from studio.session.manifest import MANIFEST_NAME
from studio.session import (BoardCapture, Calibration, Camera, ChartCapture, Light, Manifest,
                            MultispectralCapture, MultispectralImage, Rig, Session, Take, Video)
from studio.synth.board import BoardMotion, ChArUcoSpec
from studio.synth.cameras import RigLayout, make_rig_layout
from studio.core.charts import CHART_NAMES, chart
from studio.synth.expressions import EXPRESSIONS, TakeMotion
from studio.synth.face_mesh import FaceMesh, make_face_mesh
from studio.synth.mesh_io import read_mesh
from studio.synth.multispectral import MultispectralCamera, capture_chart, chart_pose, write_calibration
from studio.synth.presets import Preset, preset as get_preset
from studio.synth.render import SubjectRenderer
from studio.synth.rig_script import TakeTiming, VirtualHost
from studio.synth.scenes import BoardScene, ChartScene, FaceScene
from studio.synth.shoot import film
from studio.synth.skin_maps import make_skin_maps
from studio.synth.truth import TRUTH_FORMAT, TruthWriter

__all__ = ["synthesize", "SynthResult", "EPOCH", "STROBE_HZ", "STROBE_WIDTH_US"]

#: The virtual shoot's host clock starts at 2024-05-01 10:00:00 UTC (deterministic output).
EPOCH = 1714557600.0
STROBE_HZ = 29.97
STROBE_WIDTH_US = 2000
PAUSE_S = 0.8  # between recordings


@dataclass
class SynthResult:
    out: Path
    session: Path
    truth: Path
    preset: str
    seed: int
    takes: list[str]
    seconds: float
    frames_written: int
    stats: dict = field(default_factory=dict)


class _Progress:
    """Maps stage-local progress onto the job's [0, 1] with weights."""

    def __init__(self, ctx, weights: dict[str, float]):
        self.ctx = as_progress(ctx)
        total = sum(weights.values())
        self.starts, acc = {}, 0.0
        for k, w in weights.items():
            self.starts[k] = (acc / total, w / total)
            acc += w

    def __call__(self, stage: str):
        s, w = self.starts[stage]

        def report(fraction: float, message: str = "") -> None:
            self.ctx.progress(s + w * min(max(fraction, 0.0), 1.0), message)
        return report


def _manifest_rig(rig: RigLayout) -> Rig:
    cams = [Camera(c.id, c.number, c.pair, c.side, c.filter_name, c.model, (c.width, c.height), 29.97, "bt709")
            for c in rig.cameras]
    lights = [Light(p.number, p.name, p.illuminant, tuple(float(x) for x in p.position)) for p in rig.lights]
    return Rig("virtual rig (studio synth)", 29.97, cams, lights,
               {"freq_hz": STROBE_HZ, "width_us": STROBE_WIDTH_US, "phase_us": 0})


def _timing_dict(t: TakeTiming) -> dict:
    return {k: getattr(t, k) for k in ("name", "expression", "start", "stop", "trigger", "stop_trigger",
                                        "strobe_on", "strobe_off", "period_s", "width_s", "phase_s", "marks")}


def synthesize(ctx, out: str | Path, preset: str | Preset = "tiny", *, frames: int | None = None,
               expressions: list[str] | None = None, seed: int = 0, mesh: str | Path | None = None,
               filter_name: str | None = None, force: bool = False, calibration: bool = True) -> SynthResult:
    """Render a synthetic session into ``out/session`` and its ground truth into ``out/truth``.

    Parameters
    ----------
    ctx : the job context (progress and cancel) or None to run without reporting.
    out : output folder (created). Existing ``session``/``truth`` in it are replaced only with
        ``force``.
    preset : "tiny", "demo", "hd" or a :class:`Preset`.
    frames : frames per take (default: the preset's).
    expressions : takes to film (default: the preset's; names from :data:`EXPRESSIONS`).
    seed : everything random derives from it (same seed → same files).
    mesh : a user OBJ/PLY with UVs in the face layout instead of the procedural head.
    filter_name : the right cameras' filter (default :data:`studio.core.library.DEFAULT_FILTER`).
    calibration : also film the charts, boards and multispectral captures.
    """
    t_start = time.perf_counter()
    p = get_preset(preset) if isinstance(preset, str) else preset
    if expressions is not None:
        unknown = [e for e in expressions if e not in EXPRESSIONS]
        if unknown:
            raise ValueError(f"unknown expression(s) {unknown}; known: {', '.join(EXPRESSIONS)}")
        if len(set(expressions)) != len(expressions):
            raise ValueError(f"expressions listed twice: {expressions}")
    p = p.with_overrides(frames, tuple(expressions) if expressions else None)
    filt = filter_name or library.DEFAULT_FILTER
    library.load_filter(filt)  # fails early with the list of filters
    if mesh is not None and not Path(mesh).is_file():
        raise FileNotFoundError(f"mesh file not found: {mesh}")
    out = Path(out)
    final_session, final_truth = out / "session", out / "truth"
    # --force replaces only what the virtual rig made: a real shoot is never deleted
    not_ours = _not_synthetic(out)
    if not_ours:
        raise FileExistsError(f"{not_ours}; studio synth writes only into a new folder or over its own "
                              f"outputs — choose another --out (nothing was changed)")
    if (final_session.exists() or final_truth.exists()) and not force:
        raise FileExistsError(f"{out} already holds a synthetic session; pass force=True (--force) to replace it")
    tmp = out / ".synth-partial"
    if tmp.exists():
        shutil.rmtree(tmp)  # a previous run that did not finish
    s_dir, t_dir = tmp / "session", tmp / "truth"
    s_dir.mkdir(parents=True)
    prog = _Progress(ctx, {"setup": 2, "charts": 6 if calibration else 0.001, "boards": 10 if calibration else 0.001,
                           "multispectral": 3 if calibration else 0.001, "takes": 60})
    try:
        result = _shoot(p, seed, s_dir, t_dir, filt, mesh, calibration, prog)
        # move into place: the previous outputs (if forced) go only now
        for final, part in ((final_session, s_dir), (final_truth, t_dir)):
            if final.exists():
                shutil.rmtree(final)
            part.rename(final)
        shutil.rmtree(tmp, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    result.update(seconds=time.perf_counter() - t_start)
    return SynthResult(out, final_session, final_truth, p.name, int(seed), list(p.expressions),
                       result["seconds"], result["frames"], result)


def _not_synthetic(out: Path) -> str:
    """Why ``out`` holds something the virtual rig did not make ("" when it holds only its own
    ``session``/``truth`` folders, or nothing). Read without the session layer's validation: a
    damaged manifest still says whose it is, and a folder we cannot tell is not ours."""
    import json

    def kind(manifest: Path) -> str | None:
        try:
            data = json.loads(manifest.read_text(encoding="utf-8"))
        except (OSError, ValueError, RecursionError):
            return None
        source = data.get("source") if isinstance(data, dict) else None
        return source.get("kind") if isinstance(source, dict) else None

    if out.exists() and not out.is_dir():
        return f"{out} is a file, not a folder"
    if (out / MANIFEST_NAME).exists():
        return f"{out} is itself a session folder ({kind(out / MANIFEST_NAME) or 'unknown'} source)"
    session, truth = out / "session", out / "truth"
    if session.exists():
        k = kind(session / MANIFEST_NAME) if session.is_dir() else None
        if k != "synthetic":
            what = f"a {k} session" if k else "something that is not a session made by studio synth"
            return f"{session} holds {what}"
    if truth.exists():
        try:
            fmt = json.loads((truth / "truth.json").read_text(encoding="utf-8")).get("format")
        except (OSError, ValueError, AttributeError, RecursionError):
            fmt = None
        if fmt != TRUTH_FORMAT:
            return f"{truth} is not a ground truth written by studio synth (no {TRUTH_FORMAT} truth.json)"
    return ""


def _shoot(p: Preset, seed: int, s_dir: Path, t_dir: Path, filt: str, mesh_path, calibration: bool, prog) -> dict:
    report = prog("setup")
    report(0.0, "subject and rig")
    maps = make_skin_maps(p.texture_size, seed)
    if mesh_path is not None:
        face: FaceMesh = read_mesh(mesh_path)
    else:
        face = make_face_mesh(p.mesh_resolution)
    rig = make_rig_layout(p.width, p.height, seed, filter_name=filt)
    renderer = SubjectRenderer(rig, maps, face)
    truth = TruthWriter(t_dir)
    try:
        return _shoot_with(p, seed, s_dir, truth, filt, mesh_path, face, maps, rig, renderer, calibration, prog)
    finally:
        truth.close()


def _shoot_with(p, seed, s_dir, truth, filt, mesh_path, face, maps, rig, renderer, calibration, prog) -> dict:
    report = prog("setup")
    report(0.5, "ground truth of the subject")
    illum = library.illuminant(rig.illuminant)
    truth.subject(maps, face)
    host = VirtualHost(s_dir / "rig-log.jsonl", epoch=EPOCH)
    host.connect()
    host.lights(True)
    host.configure_strobe(STROBE_HZ, STROBE_WIDTH_US)
    host.note(f"virtual shoot: preset {p.name}, seed {seed}")
    report(1.0, "ready")
    recordings: dict[str, dict] = {}
    frames_written = 0
    period = 1001.0 / 30000.0
    cal = Calibration()

    def record(name, expression, n_flashes):
        # n flashes: the strobe runs (n − ½) periods (STROBE ON fires the first at once); the
        # recording adds the rig script's dark lead-in and tail around them
        host.wait_until(host.now + PAUSE_S)
        return host.record(name, expression, (n_flashes - 0.5) * period, strobe=True)

    def rel_videos(folder: str, cams) -> tuple[dict, dict]:
        rel = {c.id: f"{folder}/{c.id}.mp4" for c in cams}
        return rel, {cid: s_dir / r for cid, r in rel.items()}

    if calibration:
        rep = prog("charts")
        for i, name in enumerate(CHART_NAMES):
            ch = chart(name)
            timing = record(f"calibration-{name}", "", p.chart_frames)
            rel, paths = rel_videos(f"calibration/charts/{name}", rig.cameras)
            scene = ChartScene(ch, rig, illum, p.target_supersample, p.blur_sigma)
            filmed = film(scene, rig.cameras, timing, paths, seed * 1000 + 11 + i, crf=p.crf,
                          progress=lambda f, m, i=i: rep((i + f) / len(CHART_NAMES), m))
            cal.charts.append(ChartCapture(name, {c: Video(rel[c], filmed.frames(c)) for c in rel}))
            frames_written += sum(filmed.frames(c.id) for c in rig.cameras)
            recordings[timing.name] = {"kind": "chart", "chart": name, "timing": _timing_dict(timing),
                                       "flash_times": filmed.flash_times,
                                       "timelines": {c: tl.to_dict() for c, tl in filmed.timelines.items()},
                                       "pose": {"R": scene.pose[0].tolist(), "t": scene.pose[1].tolist()},
                                       "spectra": ch.spectra.tolist(), "patch_names": list(ch.patch_names)}
        rep = prog("boards")
        spec = ChArUcoSpec()
        pairs = sorted({c.pair for c in rig.cameras})
        # each pair's sweep, then the rig-wide one (pair 0: every camera films it) that links them
        sweeps = [(k, list(rig.pair(k)), p.board_frames, f"pair{k}") for k in pairs]
        sweeps.append((0, list(rig.cameras), p.rig_board_flashes, "rig"))
        for i, (k, cams, n_flashes, folder) in enumerate(sweeps):
            name = f"calibration-board-{folder}"
            timing = record(name, "", n_flashes)
            motion = BoardMotion(spec, k, n_flashes * period, seed)
            poses = []
            rel, paths = rel_videos(f"calibration/board/{folder}", cams)
            filmed = film(BoardScene(motion, rig, p.target_supersample, p.blur_sigma), cams, timing, paths,
                          seed * 1000 + 21 + k, crf=p.crf,
                          on_flash=lambda f, tf, imgs, aux, tm=timing, mo=motion: poses.append(
                              {"R": mo.pose(tf - tm.strobe_on)[0].tolist(),
                               "t": mo.pose(tf - tm.strobe_on)[1].tolist()}),
                          progress=lambda f, m, i=i: rep((i + f) / len(sweeps), m))
            cal.boards.append(BoardCapture(k, spec.to_dict(), {c: Video(rel[c], filmed.frames(c)) for c in rel}))
            frames_written += sum(filmed.frames(c.id) for c in cams)
            recordings[timing.name] = {"kind": "board", "pair": k, "board": spec.to_dict(),
                                       "timing": _timing_dict(timing), "flash_times": filmed.flash_times,
                                       "timelines": {c: tl.to_dict() for c, tl in filmed.timelines.items()},
                                       "board_poses": poses}
        rep = prog("multispectral")
        ms = MultispectralCamera.default(*p.multispectral_size)
        write_calibration(ms, s_dir / "calibration" / "multispectral" / "calibration.json")
        host.note("multispectral capture of the charts (strobe off, panels steady)")
        for i, name in enumerate(CHART_NAMES):
            folder = f"calibration/multispectral/{name}"
            entries = capture_chart(ms, chart(name), rig.lights, illum, s_dir / folder, folder, seed + i,
                                    progress=lambda f, m, i=i: rep((i + f) / len(CHART_NAMES), m))
            cal.multispectral.append(MultispectralCapture(
                name, "virtual LCTF multispectral camera", 12,
                [MultispectralImage(e["band_nm"], e["exposure_ms"], e["path"]) for e in entries],
                "calibration/multispectral/calibration.json"))
        geo = ms.camera()
        recordings["multispectral"] = {"kind": "multispectral", "camera": ms.to_dict(),
                                       "exposure_ratios": [0.25, 1.0, 4.0],
                                       "geometry": {"K": geo.K.tolist(), "R": geo.R.tolist(), "t": geo.t.tolist(),
                                                    "width": geo.width, "height": geo.height},
                                       "chart_pose": {"R": chart_pose()[0].tolist(), "t": chart_pose()[1].tolist()}}

    rep = prog("takes")
    takes = []
    for i, expr in enumerate(p.expressions):
        timing = record(expr, expr, p.frames)
        duration = p.frames * period  # scene time 0 = the first flash (STROBE ON)
        motion = TakeMotion(face, expr, duration, seed, maps.hemoglobin, maps.regions)
        scene = FaceScene(renderer, motion, p.supersample, p.blur_sigma)
        rel, paths = rel_videos(f"takes/{expr}", rig.cameras)
        verts = truth.take_vertices(expr, face.n_vertices)
        weights: dict[str, list[float]] = {"strain": [], "emotion": []}

        def on_flash(f, tf, imgs, ref, expr=expr, timing=timing, scene=scene, motion=motion):
            ts = tf - timing.strobe_on
            verts.append(scene.vertices)
            weights["strain"].append(float(motion.geometry_weight(ts)))
            weights["emotion"].append(float(motion.emotion_weight(ts)))
            for cid, img in imgs.items():
                truth.depth(expr, cid, f, img.depth)
                if f == ref:
                    truth.reference(expr, cid, img)
                elif ref is not None and abs(f - ref) == 1:
                    truth.neighbour(expr, cid, "prev" if f < ref else "next", img)

        filmed = film(scene, rig.cameras, timing, paths, seed * 1000 + 31 + i, crf=p.crf,
                      on_flash=on_flash, aux_middle=True,
                      progress=lambda f, m, i=i: rep((i + f) / len(p.expressions), m))
        verts.close()
        truth.take_hemoglobin(expr, motion.strain_basis, motion.emotion_basis)
        takes.append(Take(expr, expr, {c: Video(rel[c], filmed.frames(c)) for c in rel},
                          host.host_time(timing.start), host.host_time(timing.stop)))
        frames_written += sum(filmed.frames(c.id) for c in rig.cameras)
        recordings[expr] = {"kind": "take", "expression": expr, "timing": _timing_dict(timing),
                            "flash_times": filmed.flash_times, "reference_flash": filmed.aux_flash,
                            "timelines": {c: tl.to_dict() for c, tl in filmed.timelines.items()},
                            "hemoglobin_weights": weights, "duration": duration}
    host.wait_until(host.now + PAUSE_S)
    host.close()
    manifest = Manifest(f"virtual shoot (preset {p.name}, seed {seed})", _manifest_rig(rig), takes, cal, [],
                        "rig-log.jsonl", {"kind": "synthetic", "generator": f"studio synth {__version__}",
                                          "preset": p.name, "seed": int(seed),
                                          "flashes_per_take": p.frames},
                        created=time.strftime("%Y-%m-%dT%H:%M:%S+00:00", time.gmtime(EPOCH)))
    Session.create(s_dir, manifest)
    truth.index({"generator": f"studio synth {__version__}", "preset": p.to_dict(), "seed": int(seed),
                 "clocks": {"epoch": EPOCH, "mono0": host.mono0, "note": "host t = epoch + rig time (s); "
                            "device µs = rig time · 1e6 (the firmware boots at rig time 0)"},
                 "rig": {"cameras": [c.to_dict() for c in rig.cameras], "lights": [l.to_dict() for l in rig.lights],
                         "illuminant": rig.illuminant, "base_camera": rig.base_camera, "filter": rig.filter_name},
                 "mesh": {"procedural": mesh_path is None, "source": str(mesh_path) if mesh_path else None,
                          "vertices": face.n_vertices, "triangles": face.n_faces},
                 "recordings": recordings})
    return {"frames": frames_written, "triangles": face.n_faces}
