"""Reconstruction accuracy and speed on the virtual rig, against OpenCV's StereoSGBM in the same run.

For every case (a rendered session, a take, an image source) and both matchers — the studio's
(census SGM + disparity-surface refinement) and OpenCV's ``StereoSGBM`` (MODE_HH, 5 × 5), which
runs through the *same* pipeline (rectification, subject masks, cross-pair outlier removal,
fusion, meshing), so only the matcher differs — over a run of consecutive flashes:

* **per pair**: depth error of each pair's disparities in its clear camera, over the face region
  both cameras see (:func:`studio.reconstruct.evaluate.disparity_errors`);
* **mesh**: depth error of the flash's mesh rasterised into the four clear cameras, over the face
  region some pair sees; coverage = the share of those pixels the mesh covers;
* **seconds per flash** (the whole flash: four pairs, merge, fusion, mesh attributes).

Image sources: ``reference`` — the truth's noise-free global-shutter frames (only the reference
flash and its two neighbours exist); ``decoded`` — frames assembled from the decoded H.264 videos
with the true timelines (sensor noise, 8-bit tone curve, compression; sync taken out).

Tuning used only the neutral take of the demo session (``stereo-demo``); every other case is
held out. Run (sessions from ``studio synth``, see docs/reconstruction.md)::

    .venv/bin/python benchmarks/bench_stereo.py [--flashes 8] [--cases demo-anger,...]

Results: ``benchmarks/results/stereo.json`` (per case, per method, per flash).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

DATA = Path(os.environ.get("STUDIO_BENCH_DATA", "/work/data"))
CASES = {
    # name: (session folder, take, images, role)
    "demo-neutral-reference": ("stereo-demo", "neutral", "reference", "tuning"),
    "demo-neutral-decoded": ("stereo-demo", "neutral", "decoded", "tuning"),
    "demo-anger-reference": ("stereo-demo", "anger", "reference", "held out"),
    "demo-anger-decoded": ("stereo-demo", "anger", "decoded", "held out"),
    "nofilter-anger-decoded": ("stereo-demo-nofilter", "anger", "decoded", "held out: no filter"),
    "nofilter-anger-reference": ("stereo-demo-nofilter", "anger", "reference", "held out: no filter"),
    "unseen-anger-decoded": ("stereo-unseen", "anger", "decoded", "held out: unseen head"),
    "unseen-anger-reference": ("stereo-unseen", "anger", "reference", "held out: unseen head"),
    "hd-neutral-decoded": ("stereo-hd", "neutral", "decoded", "held out: hd"),
    "hd-neutral-reference": ("stereo-hd", "neutral", "reference", "held out: hd"),
}
METHODS = ("sgm-spline", "opencv-sgbm")


def _stats(errors: list[np.ndarray]) -> dict:
    from studio.reconstruct.evaluate import error_stats

    e = np.concatenate(errors) if errors else np.zeros(0)
    return error_stats(e)


def run_case(name: str, flashes: int) -> dict:
    from studio.reconstruct.evaluate import disparity_errors, mesh_depth_errors, truth_view
    from studio.reconstruct.pipeline import ReconstructParams, Reconstructor
    from studio.reconstruct.truth_source import TruthSource
    from studio.reconstruct.stereo import StereoParams

    folder, take, images, role = CASES[name]
    root = DATA / folder
    src = TruthSource(root, images=images)
    gt = src.truth
    available = src.flashes(take)
    ref = gt.reference_flash(take)
    if images == "reference":
        seq = available
    else:  # a run of consecutive flashes ending at the reference flash (the prior builds up)
        seq = [f for f in range(ref - flashes + 1, ref + 1) if f in available]
    out = {"case": name, "session": str(root), "take": take, "images": images, "role": role,
           "flashes": seq, "methods": {}}
    for method in METHODS:
        params = ReconstructParams(stereo=StereoParams(method=method))
        rc = Reconstructor(src, params)
        per_flash, pair_err, mesh_err, cover, secs = [], [], [], [], []
        for f in seq:
            res = rc.flash(take, f)
            pe = []
            for k, pr in res.pairs.items():
                if pr.disparity is None:
                    continue
                left, right = gt.pair(k)
                e, face = disparity_errors(rc.rects[k], pr.disparity.disparity, truth_view(gt, take, left.id, f),
                                           truth_view(gt, take, right.id, f))
                pe.append(e[face & np.isfinite(e)])
            me = mesh_depth_errors(gt, take, f, res.mesh.vertices, res.mesh.faces)
            pair_err += pe
            mesh_err.append(me["errors"])
            cover.append(me["coverage"])
            secs.append(res.seconds["total"])
            ps = _stats(pe)
            per_flash.append({"flash": f, "seconds": res.seconds, "triangles": res.mesh.n_faces,
                              "pairs": {"median": ps["median"], "p95": ps["p95"]},
                              "mesh": {k: me[k] for k in ("median", "p95", "mean_signed", "coverage")},
                              "agreement_mm": res.agreement.per_pair, "problems": res.problems})
            print(f"  {name} {method} flash {f}: pairs {ps['median']:.3f}/{ps['p95']:.2f} mm, mesh "
                  f"{me['median']:.3f}/{me['p95']:.2f} mm (bias {me['mean_signed']:+.2f}), coverage "
                  f"{me['coverage']:.3f}, {res.seconds['total']:.1f} s", flush=True)
        steady = per_flash[1:] if len(per_flash) > 2 else per_flash
        out["methods"][method] = {
            "pairs": _stats(pair_err), "mesh": _stats(mesh_err), "coverage": float(np.mean(cover)),
            "mesh_after_first_flash": {"median": float(np.median([p["mesh"]["median"] for p in steady])),
                                       "p95": float(np.median([p["mesh"]["p95"] for p in steady]))},
            "seconds_per_flash_median": float(np.median(secs)), "seconds_first_flash": float(secs[0]),
            "per_flash": per_flash}
    src.close()
    return out


def run_speed(repeats: int = 3) -> dict:
    """Seconds per demo flash (four pairs, merge, fusion, mesh attributes), the studio's matcher and
    SGBM through the same pipeline, the images already in memory (so decoding is not timed), the
    best of ``repeats`` after a warm-up flash; with the load average, since the machine is shared."""
    from studio.reconstruct.pipeline import ReconstructParams, Reconstructor
    from studio.reconstruct.truth_source import TruthSource
    from studio.reconstruct.stereo import StereoParams

    src = TruthSource(DATA / "stereo-demo", images="reference")
    take = "neutral"
    flashes = src.flashes(take)
    cache = {(f, c): src.image(take, f, c) for f in flashes for c in src.truth.cameras}

    class Cached:
        cameras = src.cameras
        flashes = src.flashes

        @staticmethod
        def image(t, f, c):
            return cache[(f, c)]

    out = {"load_average_before": os.getloadavg()}
    for method in METHODS:
        rc = Reconstructor(Cached(), ReconstructParams(stereo=StereoParams(method=method)))
        rc.flash(take, flashes[0])
        times, parts, cpu = [], [], []
        for _ in range(repeats):
            rc.reset()
            c0 = time.process_time()
            res = rc.flash(take, flashes[0])           # from scratch (the pyramid)
            c1 = time.process_time()
            res2 = rc.flash(take, flashes[1])          # with the previous flash as the prior
            c2 = time.process_time()
            times.append((res.seconds["total"], res2.seconds["total"]))
            cpu.append((c1 - c0, c2 - c1))
            parts.append(res2.seconds)
        best = min(range(repeats), key=lambda i: times[i][1])
        # CPU seconds (all threads) do not depend on how many other processes share the cores:
        # on an otherwise idle 2-core machine a flash takes at least cpu/2 and at most cpu seconds
        out[method] = {"first_flash_s": min(t[0] for t in times), "next_flash_s": times[best][1],
                       "first_flash_cpu_s": min(c[0] for c in cpu), "next_flash_cpu_s": min(c[1] for c in cpu),
                       "breakdown_s": {k: round(v, 3) for k, v in parts[best].items()}}
        print(f"speed {method}: first flash {out[method]['first_flash_s']:.1f} s "
              f"({out[method]['first_flash_cpu_s']:.1f} CPU s), next flash {out[method]['next_flash_s']:.1f} s "
              f"({out[method]['next_flash_cpu_s']:.1f} CPU s) {out[method]['breakdown_s']}", flush=True)
    out["load_average_after"] = os.getloadavg()
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--flashes", type=int, default=8, help="consecutive decoded flashes per case")
    ap.add_argument("--cases", default=",".join(CASES), help="comma-separated case names")
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "stereo.json"))
    ap.add_argument("--speed", action="store_true", help="only the seconds-per-flash measurement")
    a = ap.parse_args()
    results = {"benchmark": "bench_stereo", "when": time.strftime("%Y-%m-%dT%H:%M:%S"),
               "machine": {"cpus": os.cpu_count(), "platform": platform.platform(),
                           "load_average_start": os.getloadavg()}, "cases": {}}
    out = Path(a.out)
    if out.exists():  # keep the cases (and the speed figures) not re-run
        try:
            prev = json.loads(out.read_text())
            results["cases"] = prev.get("cases", {})
            if "speed" in prev:
                results["speed"] = prev["speed"]
        except (OSError, ValueError):
            pass
    if a.speed:
        results["speed"] = run_speed()
        out.parent.mkdir(parents=True, exist_ok=True)
        if out.exists():
            prev = json.loads(out.read_text())
            prev["speed"] = results["speed"]
            results = prev
        out.write_text(json.dumps(results, indent=1, default=float))
        return
    for name in [c for c in a.cases.split(",") if c]:
        folder = DATA / CASES[name][0]
        if not (folder / "truth" / "truth.json").exists():
            print(f"skip {name}: {folder} not rendered (see the module docstring)")
            continue
        print(f"{name}:", flush=True)
        results["cases"][name] = run_case(name, a.flashes)
        results["machine"]["load_average_end"] = os.getloadavg()
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(results, indent=1, default=float))
    print("\ncase | method | pairs median/p95 | mesh median/p95 | coverage | s/flash")
    for name, c in results["cases"].items():
        for m, r in c["methods"].items():
            print(f"{name} | {m} | {r['pairs']['median']:.3f}/{r['pairs']['p95']:.2f} | "
                  f"{r['mesh']['median']:.3f}/{r['mesh']['p95']:.2f} | {r['coverage']:.3f} | "
                  f"{r['seconds_per_flash_median']:.1f}")


if __name__ == "__main__":
    main()
