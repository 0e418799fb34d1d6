"""Does the filter advisor predict the ROI error a user will see? (issue 12 item 4)

For every library camera × CIE LED-B1…B5 × library filter: the advisor's predicted median error
of a +50 % blood change on a 25-texel ROI with the joint temporal estimator
(:func:`studio.core.filter_advisor.predicted_roi_error`: Cramér-Rao bound averaged over the ROI +
the model-mismatch floor calibrated on the tuning spectra), against the error measured by the
semi-synthetic protocol on the **held-out** Xiao spectra (odd rows, every ``--step``-th), 0.5 %
noise. Predicted from the advisor's default skin grid (what it knows without spectra) and from the
fitted parameters of the tuning spectra (even rows). Target: within ×1.5 everywhere.

Run: nice -n 10 python benchmarks/bench_advisor_prediction.py [--step 16]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from _common import save, xiao_spectra
from studio.core import library as lib
from studio.core.filter_advisor import predicted_roi_error
from studio.core.primaries import SixPrimaryModel
from studio.core.semisynthetic import track_blood_change
from studio.core.skin import fit_reflectance

LIGHTS = ("LED-B1", "LED-B2", "LED-B3", "LED-B4", "LED-B5")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--step", type=int, default=16)
    ap.add_argument("--roi", type=int, default=25)
    args = ap.parse_args()
    spectra = xiao_spectra()
    held, tune = spectra[1::2][::args.step], spectra[0::2][::args.step]
    fit_h, fit_t = fit_reflectance(held), fit_reflectance(tune)
    tuning_skin = {k: v[fit_t.valid] for k, v in fit_t.params.items() if k != "surface"}
    rows = []
    t0 = time.perf_counter()
    print(f"{'camera':<22} {'light':<7} {'filter':<17} | {'measured':>8} {'pred grid':>9} {'pred skin':>9}")
    for camera in lib.camera_names():
        clear = lib.camera_response(camera)
        for light in LIGHTS:
            for name in lib.filter_names():
                t = lib.load_filter(name)[1]
                model = SixPrimaryModel(clear, clear * t[:, None], lib.illuminant(light), name=name)
                measured = track_blood_change(held, model, 0.5, roi=args.roi, noise=0.005, fit=fit_h,
                                              joint=("temporal_joint",), per_texel=False).median_error["temporal_joint"]
                grid = predicted_roi_error(model, texels=args.roi)
                skin = predicted_roi_error(model, tuning_skin, texels=args.roi)
                rows.append({"camera": camera, "light": light, "filter": name, "measured": measured,
                             "predicted_grid": grid, "predicted_tuning_skin": skin})
                print(f"{camera:<22} {light:<7} {name:<17} | {measured:>8.3f} {grid:>9.3f} {skin:>9.3f}", flush=True)
    summary = {}
    for key in ("predicted_grid", "predicted_tuning_skin"):
        ratio = np.array([r[key] / r["measured"] for r in rows])
        within = float(np.mean((ratio <= 1.5) & (ratio >= 1 / 1.5)))
        summary[key] = {"within_x1.5": within, "ratio_median": float(np.median(ratio)),
                        "ratio_p5": float(np.percentile(ratio, 5)), "ratio_p95": float(np.percentile(ratio, 95))}
        print(f"{key}: within ×1.5 for {within:.0%} of {len(rows)} configurations; predicted/measured "
              f"median {np.median(ratio):.2f} (5-95 %: {np.percentile(ratio, 5):.2f}-{np.percentile(ratio, 95):.2f})")
    print(f"{time.perf_counter() - t0:.0f} s")
    save("advisor_prediction", {"step": args.step, "roi": args.roi, "summary": summary, "rows": rows})


if __name__ == "__main__":
    main()
