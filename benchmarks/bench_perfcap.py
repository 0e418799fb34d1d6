"""Performance capture over a whole take, against the virtual rig's truth (issue 11 targets).

On a virtual session (default: the demo preset, neutral + anger, 60 flashes per take), processed by
the studio itself up to the meshes (``studio run --until "calibrate geometric"``, then ``studio
reconstruct`` of the reference take's first flashes and the measured take), this runs the perfcap
step (optical-flow tracking, two textures, maps, files) over the take and, in the same run, the
first slice's normal-projection tracker over the same meshes as the baseline. Reported:

* tracked vertices vs the true material points, RMS per flash (mm, face region, vertices the
  reference put within 5 mm of the true surface — as tests/perfcap), for both trackers; the drift
  figure: mean RMS of the last tenth of the flashes over the first tenth's (target ≤ 1.1);
* seconds per flash of the perfcap step (tracking, textures, maps, files; target ≤ 10 s on 2 cores)
  and of each tracker alone, with the load average before and after (the machine is shared);
* the textures' seam / interior gradient energy (target ≤ 1.2×) and the flash-to-flash texel change
  where the face does not change (see ``texture_figures``).

    python benchmarks/bench_perfcap.py /tmp/perfcap-demo --make             # render + process + measure
    python benchmarks/bench_perfcap.py /tmp/perfcap-demo --take anger         # measure an existing one
    python benchmarks/bench_perfcap.py /tmp/perfcap-tiny --make --preset tiny --frames 12

Results: benchmarks/results/perfcap.json.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "perfcap"))  # the truth helpers
from _common import save  # noqa: E402
from perfcap_truth import material_points, rig_to_world, rms, to_world, true_positions  # noqa: E402


def make(out: Path, preset: str, frames: int, take: str, reference_take: str, seed: int, short_calibration: bool) -> None:
    """Render the virtual session and process it with the studio's own commands up to the meshes.
    ``short_calibration``: 4 chart flashes, a quarter of the board sweep's (≥ 12) and 10 rig-board
    flashes (the preset's resolution and take: what a shared 2-core machine renders in minutes)."""
    from studio.synth.presets import PRESETS
    from studio.synth.synthesize import synthesize

    p = PRESETS[preset]
    if short_calibration:   # the tiny preset's test shoot uses 4 / 12 / 10 (tests/perfcap/conftest.py)
        p = replace(p, chart_frames=4, board_frames=max(12, p.board_frames // 4), rig_board_frames=10)
    if not (out / "session" / "session.json").is_file():
        synthesize(None, out, p, frames=frames, expressions=[reference_take, take], seed=seed)
    s = str(out / "session")
    studio = [sys.executable, "-m", "studio"]
    for args in (["run", s, "--until", "calibrate geometric", "--quiet"],
                 ["reconstruct", s, "--take", reference_take, "--flashes", "0:2", "--quiet"],
                 ["reconstruct", s, "--take", take, "--quiet"]):
        print("$ studio", " ".join(args), flush=True)
        code = subprocess.run(studio + args, stdout=subprocess.DEVNULL).returncode
        if code not in (0, 1):   # 1: problems named on stderr (a pair left out of a flash), the rest done
            raise SystemExit(f"studio {' '.join(args)} failed (exit {code})")


def _face_vertices(gt, ref, sim):
    """(cell, bary) of each reference vertex's true material point and the mask of vertices
    measured (the truth's face region, within 5 mm of the true surface at the reference flash)."""
    from studio.reconstruct.evaluate import face_region

    cell, bary, d0 = material_points(gt, ref.take, ref.flash, to_world(ref.vertices, sim))
    mesh = gt.mesh()
    uv = np.einsum("kj,kjc->kc", bary, mesh.uv[mesh.faces[cell]].astype(np.float64))
    keep = face_region(uv[:, 0], uv[:, 1]) & (d0 < 5.0)
    return cell[keep], bary[keep], keep, float(rms(d0[keep]))


def material_rms(gt, take, flashes, verts, sim, cell, bary, keep) -> list[float]:
    return [rms(np.linalg.norm(to_world(v[keep], sim) - true_positions(gt, take, f, cell, bary), axis=1))
            for f, v in zip(flashes, verts)]


def drift(series: list[float]) -> dict:
    n = max(1, len(series) // 10)
    first, last = float(np.mean(series[:n])), float(np.mean(series[-n:]))
    return {"rms_mean_mm": float(np.mean(series)), "rms_max_mm": float(np.max(series)), "first_tenth_mm": first,
            "last_tenth_mm": last, "last_over_first": last / first, "flashes_per_tenth": n}


def baseline_tracking(session, take: str, ref, flashes: list[int]):
    """The first slice's normal-projection tracker over the take's meshes: (vertices, seconds)."""
    from studio.perfcap.steps import _meshes
    from studio.perfcap.track import Tracker
    from studio.reconstruct.ply import read_flash_ply

    meshes = _meshes(session.manifest, take)
    tracker = Tracker(ref.n_vertices, ref.faces)
    prev, out, secs = ref.vertices, [], []
    for f in flashes:
        mesh = read_flash_ply(session.path(meshes[f]))
        t = time.perf_counter()
        res = tracker.track(prev, mesh)
        secs.append(time.perf_counter() - t)
        prev = res.vertices if res.matched.mean() >= 0.5 else ref.vertices
        out.append(res.vertices)
    return out, secs


def flow_tracking(session, take: str, ref, flashes: list[int], each=None):
    """The optical-flow tracker alone over the take (as the perfcap step drives it, without textures
    and maps): (vertices, seconds, CPU seconds, summaries); ``each(k, vertices)`` after every flash."""
    from studio.perfcap.flow import FlowTracker
    from studio.perfcap.steps import PerfcapParams, _meshes
    from studio.reconstruct.ply import read_flash_ply
    from studio.reconstruct.sources import SessionSource

    p = PerfcapParams()
    src = SessionSource(session)
    cams, _ = src.cameras()
    meshes = _meshes(session.manifest, take)
    try:
        images = lambda t, f: {c: src.image(t, f, c) for c in cams}  # noqa: E731
        tracker = FlowTracker(ref.faces, cams, ref.vertices, images(ref.take, ref.flash), p.flow)
        prev, prev_images, out, secs, cpu, sums = None, None, [], [], [], []
        for f in flashes:
            mesh = read_flash_ply(session.path(meshes[f]))
            im = images(take, f)
            t, c = time.perf_counter(), time.process_time()
            res = tracker.track(prev, prev_images, im, mesh)
            secs.append(time.perf_counter() - t)
            cpu.append(time.process_time() - c)
            ok = res.matched.mean() >= p.min_matched
            prev, prev_images = (res.vertices, im) if ok else (None, None)
            out.append(res.vertices)
            sums.append(res.summary() | {"flash": f, "flagged": not ok})
            if each is not None:
                each(len(out) - 1, res.vertices)
    finally:
        src.close()
    return out, secs, cpu, sums


def texture_figures(root: Path, take: str, flashes: list[int]) -> dict:
    """Seam / interior gradient energy per flash (squared log-G differences of 4-neighbour texels
    whose contributing pair differs, over those whose pair is the same: the issue's figure) and the
    flash-to-flash change of the clear texture's G (median |ΔG|/G over texels valid in both)."""
    from studio.session.exr import read_exr

    seams, changes, prev = [], [], None
    for f in flashes:
        t = read_exr(root / take / f"flash-{f:04d}" / "textures.exr")
        g = np.log(np.maximum(t["G"], 1e-4))
        v = (t["valid"] > 0.5) & np.isfinite(t["G"])
        seam, inner = [], []
        for a, b in (((slice(None), slice(0, -1)), (slice(None), slice(1, None))),
                     ((slice(0, -1), slice(None)), (slice(1, None), slice(None)))):
            ok = v[a] & v[b]
            d = (g[a] - g[b])[ok] ** 2
            across = (t["contribution"][a] != t["contribution"][b])[ok]
            seam.append(d[across])
            inner.append(d[~across])
        seam, inner = np.concatenate(seam), np.concatenate(inner)
        seams.append(float(seam.mean() / inner.mean()) if seam.size and inner.size else float("nan"))
        if prev is not None:
            both = v & prev[1]
            changes.append(float(np.median(np.abs(t["G"][both] - prev[0][both]) / np.maximum(prev[0][both], 1e-4))))
        prev = (t["G"], v)
    return {"seam_over_interior_per_flash": seams, "seam_over_interior_median": float(np.nanmedian(seams)),
            "flash_to_flash_relative_change_median": float(np.median(changes)) if changes else None}


def scale_figures(folder: Path, gt, take: str) -> dict:
    """Where the 0.74–0.89 scale between the session's linear frames and the truth's images comes
    from. Per camera and channel, at the take's reference flash over the face's pixels: ``ratio`` =
    median(FlashReader linear / truth "gains applied" image); the truth image is k_c·(w_d·ρ + w_s)
    (studio.synth.render) while the calibrated tone curve decodes to ρ relative to the chart's white
    diffuser (studio.core.tone_curve: the neutral patches pin white = 1), i.e. to
    x / (k_c · w_d,chart). So ratio · k_c should be one constant over every camera and channel, equal
    to 1 / w_d,chart — the panels' irradiance at the chart (studio.synth.scenes.ChartScene's pose)."""
    from studio.reconstruct.sources import SessionSource
    from studio.synth.cameras import FACE_CENTRE
    from studio.synth.planar import rotation_xyz
    from studio.synth.render import shade

    src = SessionSource(folder / "session")
    f = gt.reference_flash(take)
    out = {}
    try:
        for cid in sorted(src.cameras()[0]):
            lin = src.image(take, f, cid)
            t = gt.reference(take, cid)
            true = np.stack([t[c] for c in "RGB"], axis=-1)
            face = (t["depth"] > 0) & (true[..., 1] > 0.05) & np.isfinite(lin).all(-1)
            ratio = np.median(lin[face] / true[face], axis=0)
            k = np.asarray(gt.camera(cid).gains, float)
            out[cid] = {"ratio": ratio.round(4).tolist(), "k_c": k.round(4).tolist(),
                        "ratio_times_k_c": (ratio * k).round(4).tolist()}
    finally:
        src.close()
    r = rotation_xyz(-2.0, 0.0, 1.5)   # ChartScene's pose (studio/synth/scenes.py): at the face's place
    centre = (FACE_CENTRE + np.array([0.0, -20.0, 10.0]))[None].astype(np.float32)
    cams = np.array([gt.camera(c).centre for c in out])
    wd, _ = shade(centre, (r @ [0.0, 0.0, 1.0])[None].astype(np.float32), cams.mean(0), gt.lights)
    prod = np.array([v["ratio_times_k_c"] for v in out.values()])
    return {"per_camera": out, "ratio_range": [float(min(min(v["ratio"]) for v in out.values())),
                                               float(max(max(v["ratio"]) for v in out.values()))],
            "ratio_times_k_c_mean": float(prod.mean()), "ratio_times_k_c_cv": float(prod.std() / prod.mean()),
            "one_over_wd_chart_centre": float(1.0 / wd[0])}


def track_only(a, session, gt, load) -> None:
    """Drift of both trackers over the take, tracking seconds per flash (the reference is made by
    the perfcap step's own code on first need, as in a run)."""
    from studio.perfcap.reference import load_reference
    from studio.perfcap.steps import PerfcapParams, _Context, _meshes

    ref_path = session.path("perfcap") / "reference.npz"
    if not ref_path.is_file():
        from studio.engine.progress import as_progress

        _Context(as_progress(None), session, PerfcapParams(reference_take=a.reference_take)).source.close()
    ref = load_reference(ref_path)
    flashes = sorted(_meshes(session.manifest, a.take))
    sim = rig_to_world(session, gt)
    cell, bary, keep, ref_rms = _face_vertices(gt, ref, sim)
    base, base_secs = baseline_tracking(session, a.take, ref, flashes)
    load["after baseline"] = os.getloadavg()
    base_rms = material_rms(gt, a.take, flashes, base, sim, cell, bary, keep)
    print(f"baseline per flash RMS mm: {np.round(base_rms, 3).tolist()}", flush=True)

    def each(k, v):   # progress while it runs: the flow tracker's error flash by flash
        e = material_rms(gt, a.take, [flashes[k]], [v], sim, cell, bary, keep)[0]
        print(f"flow flash {flashes[k]}: {e:.3f} mm (baseline {base_rms[k]:.3f}), load {os.getloadavg()[0]:.1f}",
              flush=True)

    flow, secs, cpu, sums = flow_tracking(session, a.take, ref, flashes, each)
    load["after flow"] = os.getloadavg()
    flow_rms = material_rms(gt, a.take, flashes, flow, sim, cell, bary, keep)
    result = {"session": str(a.folder), "preset": a.preset, "take": a.take, "flashes": len(flashes), "mode": "track-only",
              "reference": {"take": ref.take, "flash": ref.flash, "vertices": ref.n_vertices, "charts": ref.meta.get("charts"),
                            "vs_true_surface_rms_mm": ref_rms, "vertices_measured": int(keep.sum())},
              "flow": {"per_flash_rms_mm": flow_rms, **drift(flow_rms), "per_flash": sums,
                       "track_seconds_median": float(np.median(secs)), "track_cpu_seconds_median": float(np.median(cpu)),
                       "anchor_frames": int(sum(s["anchor_frame"] for s in sums)),
                       "flagged": [s["flash"] for s in sums if s["flagged"]]},
              "baseline_normal_projection": {"per_flash_rms_mm": base_rms, **drift(base_rms),
                                             "track_seconds_median": float(np.median(base_secs))},
              "linear_vs_truth_scale": scale_figures(a.folder, gt, a.take),
              "load_average_1_5_15": load}
    save(a.name, result)
    f, b = result["flow"], result["baseline_normal_projection"]
    print(f"{a.preset} {a.take}, {len(flashes)} flashes, track only (load {load['before'][0]:.1f} → "
          f"{load['after baseline'][0]:.1f})")
    print(f"  flow:     RMS {f['rms_mean_mm']:.3f} mm (max {f['rms_max_mm']:.3f}), last/first tenth "
          f"{f['last_over_first']:.2f}, anchor frames {f['anchor_frames']}, flagged {f['flagged']}, "
          f"{f['track_seconds_median']:.1f} s ({f['track_cpu_seconds_median']:.1f} CPU s) per flash")
    print(f"  baseline: RMS {b['rms_mean_mm']:.3f} mm (max {b['rms_max_mm']:.3f}), last/first tenth "
          f"{b['last_over_first']:.2f}, {b['track_seconds_median']:.1f} s per flash")
    print(f"  reference vs true surface {ref_rms:.3f} mm RMS")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("folder", type=Path, help="the virtual shoot (what `studio synth --out` made)")
    ap.add_argument("--make", action="store_true", help="render and process it first (minutes)")
    ap.add_argument("--make-only", action="store_true", help="render and process it, measure nothing")
    ap.add_argument("--short-calibration", action="store_true", help="a quarter of the calibration footage")
    ap.add_argument("--preset", default="demo")
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--take", default="anger")
    ap.add_argument("--reference-take", default="neutral")
    ap.add_argument("--seed", type=int, default=11)
    ap.add_argument("--name", default="perfcap", help="results file name")
    ap.add_argument("--track-only", action="store_true",
                    help="the two trackers only (no textures, maps, files): drift and tracking seconds")
    a = ap.parse_args()
    if a.make or a.make_only:
        make(a.folder, a.preset, a.frames, a.take, a.reference_take, a.seed, a.short_calibration)
    if a.make_only:
        return

    from studio.perfcap.reference import load_reference
    from studio.perfcap.steps import PerfcapParams, perfcap_session
    from studio.session import Session
    from studio.synth.truth import GroundTruth

    session = Session.open(a.folder / "session", check_files=False)
    gt = GroundTruth(a.folder / "truth")
    load = {"before": os.getloadavg()}
    if a.track_only:
        return track_only(a, session, gt, load)
    params = PerfcapParams(reference_take=a.reference_take)
    t0, c0 = time.perf_counter(), time.process_time()
    summary = perfcap_session(None, session, a.take, params)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0   # process CPU: every thread's
    load["after perfcap"] = os.getloadavg()
    root = session.path("perfcap")
    ref = load_reference(root / "reference.npz")
    flashes = summary["vertex_flashes"]
    verts = np.load(root / a.take / "vertices.npy", allow_pickle=False).astype(np.float64)
    base, base_secs = baseline_tracking(session, a.take, ref, flashes)
    load["after baseline"] = os.getloadavg()
    sim = rig_to_world(session, gt)
    cell, bary, keep, ref_rms = _face_vertices(gt, ref, sim)
    flow_rms = material_rms(gt, a.take, flashes, verts, sim, cell, bary, keep)
    base_rms = material_rms(gt, a.take, flashes, base, sim, cell, bary, keep)
    entries = summary["flashes"]
    stage = {k: float(np.median([e["stage_seconds"][k] for e in entries if "stage_seconds" in e]))
             for k in ("track", "textures", "maps", "files")}
    result = {
        "session": str(a.folder), "preset": a.preset, "take": a.take, "flashes": len(flashes),
        "reference": {"take": ref.take, "flash": ref.flash, "vertices": ref.n_vertices,
                      "charts": ref.meta.get("charts"), "vs_true_surface_rms_mm": ref_rms,
                      "vertices_measured": int(keep.sum())},
        "flow": {"per_flash_rms_mm": flow_rms, **drift(flow_rms),
                 "anchored_share": [e["tracking"].get("anchored") for e in entries if "tracking" in e],
                 "anchor_frames": int(sum(bool(e["tracking"].get("anchor_frame")) for e in entries if "tracking" in e)),
                 "flagged": [e["flash"] for e in entries if e.get("flagged")]},
        "baseline_normal_projection": {"per_flash_rms_mm": base_rms, **drift(base_rms),
                                       "track_seconds_median": float(np.median(base_secs))},
        "seconds": {"perfcap_wall": wall, "perfcap_cpu": cpu,
                    "cpu_per_flash_incl_setup": cpu / max(1, len(flashes)), "per_flash": [e.get("seconds") for e in entries],
                    "per_flash_median": float(np.median([e["seconds"] for e in entries if "seconds" in e])),
                    "stage_median": stage, "setup": summary["setup_seconds"]},
        "textures": texture_figures(root, a.take, flashes),
        "linear_vs_truth_scale": scale_figures(a.folder, gt, a.take),
        "load_average_1_5_15": load,
    }
    save(a.name, result)
    f, b, s = result["flow"], result["baseline_normal_projection"], result["seconds"]
    print(f"{a.preset} {a.take}, {len(flashes)} flashes (load {load['before'][0]:.1f} → {load['after baseline'][0]:.1f})")
    print(f"  flow:     RMS {f['rms_mean_mm']:.3f} mm (max {f['rms_max_mm']:.3f}), last/first tenth "
          f"{f['last_over_first']:.2f}, anchor frames {f['anchor_frames']}, flagged {f['flagged']}")
    print(f"  baseline: RMS {b['rms_mean_mm']:.3f} mm (max {b['rms_max_mm']:.3f}), last/first tenth "
          f"{b['last_over_first']:.2f}")
    print(f"  seconds per flash (median wall) {s['per_flash_median']:.1f}: {s['stage_median']}; CPU s per flash "
          f"{s['cpu_per_flash_incl_setup']:.1f} (setup included); baseline track "
          f"{b['track_seconds_median']:.1f}")
    sc = result["linear_vs_truth_scale"]
    print(f"  linear/truth ratio {sc['ratio_range']}, × k_c: {sc['ratio_times_k_c_mean']:.3f} "
          f"(cv {sc['ratio_times_k_c_cv']:.3f}); 1/w_d at the chart {sc['one_over_wd_chart_centre']:.3f}")
    print(f"  seams / interior {result['textures']['seam_over_interior_median']:.2f}, flash-to-flash ΔG "
          f"{result['textures']['flash_to_flash_relative_change_median']}")


if __name__ == "__main__":
    main()
