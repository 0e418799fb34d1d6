"""The whole radiometric calibration of a session (issue 5 target: 8 cameras in ≤ 10 s on 2
cores), from chart videos to stored calibrations, against the ground truth of the virtual shoot.

Renders the preset's calibration captures with a one-frame neutral take (``--keep DIR`` keeps and
reuses it), then times :func:`studio.calibration.pipeline.calibrate_session` (multispectral HDR,
frame averaging, detection, sampling, joint tone/response fit with the pinv and Tikhonov baselines
and held-out predictions, writing) and compares every camera with the truth: response RMSE
(% of peak, white-normalised), tone error (linear, white = 1, up to each channel's scale), held-out
ΔE2000 (clear cameras) and relative error (all). Results: ``benchmarks/results/calibrate_session.json``.

    python benchmarks/bench_calibrate_session.py                 # demo preset: 960 × 540
    python benchmarks/bench_calibrate_session.py --preset tiny
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from _common import save  # noqa: E402

from studio.calibration import store  # noqa: E402
from studio.calibration.pipeline import calibrate_session  # noqa: E402
from studio.core.radiometric import relative_full_scale_rmse  # noqa: E402
from studio.session import Session  # noqa: E402
from studio.synth.presets import PRESETS  # noqa: E402
from studio.synth.synthesize import synthesize  # noqa: E402
from studio.synth.truth import GroundTruth  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--preset", default="demo", choices=sorted(PRESETS))
    ap.add_argument("--keep", type=Path, help="keep (and reuse) the virtual shoot here")
    ap.add_argument("--seed", type=int, default=1)
    a = ap.parse_args()
    tmp = None
    out = a.keep or Path(tmp := tempfile.mkdtemp(prefix="calib-bench-"))
    try:
        if not (out / "session" / "session.json").exists():
            t0 = time.perf_counter()
            synthesize(None, out, replace(PRESETS[a.preset], frames=1), expressions=["neutral"], seed=a.seed)
            print(f"virtual shoot ({a.preset}) in {time.perf_counter() - t0:.1f} s")
        # start from no calibration (a kept shoot holds the previous run's, recorded as artifacts)
        kept = Session.open(out / "session", check_files=False)
        kept.manifest.artifacts = [x for x in kept.manifest.artifacts if x.kind != "radiometric-calibration"]
        kept.save()
        shutil.rmtree(out / "session" / store.FOLDER, ignore_errors=True)
        runs = []
        for _ in range(2):        # the second run has warm caches (decoders, colour-science tables)
            # ... but not the session's measurement cache: this times the whole measurement
            # (benchmarks/bench_measurement_cache.py times the cached run)
            shutil.rmtree(out / "session" / "pipeline" / "cache", ignore_errors=True)
            t0 = time.perf_counter()
            run = calibrate_session(None, out / "session")
            runs.append(time.perf_counter() - t0)
        truth = GroundTruth(out / "truth")
        per_cam = {}
        for cam, cal in run.calibrations.items():
            v = truth.camera(cam)
            light = np.asarray(cal.provenance["light"])
            code = cal.patches.code[cal.patches.used]
            true_lin = v.tone.decode(code) / v.gains[None, :]
            dec = cal.tone_curve().decode(code)
            scale = (dec * true_lin).sum(axis=0) / (true_lin ** 2).sum(axis=0)
            per_cam[cam] = {"filtered": bool(cal.provenance.get("filter")),
                            "response_rmse_pct": (100 * relative_full_scale_rmse(cal.curves, v.response, light)).round(2).tolist(),
                            "tone_max_error": float(np.abs(dec - scale * true_lin).max()),
                            **{k: round(float(cal.stats[k]), 4) for k in
                               ("heldout_median_de", "heldout_p95_de", "heldout_rel_median", "heldout_rel_p95",
                                "tone_rms", "patches_used")},
                            "baselines": cal.baselines}
        clear = [c for c in per_cam.values() if not c["filtered"]]
        results = {"preset": a.preset, "cameras": len(per_cam), "errors": run.errors,
                   "seconds_first": round(runs[0], 2), "seconds_warm": round(runs[1], 2),
                   "response_rmse_pct_mean": round(float(np.mean([np.mean(c["response_rmse_pct"]) for c in per_cam.values()])), 2),
                   "tone_max_error": round(max(c["tone_max_error"] for c in per_cam.values()), 4),
                   "clear_heldout_median_de": round(float(np.median([c["heldout_median_de"] for c in clear])), 3),
                   "heldout_rel_median": round(float(np.median([c["heldout_rel_median"] for c in per_cam.values()])), 4),
                   "per_camera": per_cam}
        save("calibrate_session", results)
        print(f"{len(per_cam)} cameras in {runs[0]:.1f} s (warm {runs[1]:.1f} s); response RMSE mean "
              f"{results['response_rmse_pct_mean']} % of peak; tone max error {results['tone_max_error']}; "
              f"clear cameras held-out ΔE00 median {results['clear_heldout_median_de']}; "
              f"relative error median {results['heldout_rel_median']:.2%}; errors {run.errors}")
    finally:
        if tmp:
            shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
