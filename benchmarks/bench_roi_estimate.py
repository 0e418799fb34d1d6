"""Consistent ROI estimates on real skin (issue 12 items 1 and 3): per-texel average vs joint solve.

Semi-synthetic protocol of studio.core.semisynthetic (+50 % blood, specular 0-0.2 per texel and
frame, shading 0.7-1.0, relative noise 0.5 % and 1 %), ROIs of 25, 100 and 400 texels, on the
issue's four rig configurations, none of which any code here was tuned on:

  A  default camera (Nikon 5100, NPL), a 510-590 nm band-pass, CIE LED-B3
  B  the same under CIE LED-B5
  C  default camera, the 550 nm long-pass, LED-B3
  D  Sigma SDMerill (NPL), a 530-580 nm notch, LED-B5

(the 510-590 band-pass and 530-580 notch are not in the library: built here with the library's
logistic edges, resources/filters/generate.py). Spectra: the Xiao 2016 set split by row parity —
even rows are the **tuning** half (the lookup surfaces' skin parameters, benchmarks/
tune_lookup_skin.py, and the mismatch floor calibrated here, on the default configuration
T = Nikon + band-pass 500-600 + LED-B3), odd rows the **held-out** half; every ``--step``-th
spectrum of each half is used.

Estimators: ``temporal`` (per-texel temporal inversions averaged over the ROI, the studio's
previous ROI figure), ``temporal_joint`` (melanin from the reference frame's ROI solve, held),
``shared_joint`` (one melanin from both frames), ``three`` (RGB-only per texel).
Uncertainty: ±1σ coverage of the joint estimators' σ, statistical alone and with the mismatch
floor (a fraction of the change, added in quadrature) calibrated on the tuning half as the 68.3th
percentile of the noise-free error.

Run: nice -n 10 python benchmarks/bench_roi_estimate.py [--step 8]
"""

from __future__ import annotations

import argparse
import importlib.util
import time
from pathlib import Path

import numpy as np

from _common import save, xiao_spectra
from studio.core import library as lib
from studio.core.primaries import SixPrimaryModel
from studio.core.semisynthetic import track_blood_change
from studio.core.skin import fit_reflectance
from studio.core.spectra import resample

ROOT = Path(__file__).resolve().parents[1]
KEYS = ("temporal_joint", "shared_joint")


def _generator():
    spec = importlib.util.spec_from_file_location("filter_gen", ROOT / "resources/filters/generate.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def made_filter(kind: str, lo: float, hi: float) -> np.ndarray:
    """A band-pass or notch (33,) with the library's idealised logistic edges."""
    g = _generator()
    if kind == "bandpass":
        t = [g.T_MIN + (g.T_MAX - g.T_MIN) * g.edge(x, lo) * g.edge(x, hi, rising=False) for x in g.WL]
    else:
        t = [g.T_MIN + (g.T_MAX - g.T_MIN) * (1 - g.edge(x, lo) * g.edge(x, hi, rising=False)) for x in g.WL]
    return np.clip(resample(np.array(g.WL, float), np.array(t), interpolator="linear"), 0.0, 1.0)


def configurations() -> dict[str, SixPrimaryModel]:
    nikon, sigma = lib.DEFAULT_CAMERA, "Sigma SDMerill (NPL)"

    def pair(camera, transmittance, light, name):
        clear = lib.camera_response(camera)
        return SixPrimaryModel(clear, clear * transmittance[:, None], lib.illuminant(light), name=name)

    bp = made_filter("bandpass", 510, 590)
    return {
        "T tuning: default camera, band-pass 500-600, LED-B3": SixPrimaryModel.from_library(),
        "A default camera, 510-590 band-pass, LED-B3": pair(nikon, bp, "LED-B3", "A"),
        "B same under LED-B5": pair(nikon, bp, "LED-B5", "B"),
        "C default camera, 550 long-pass, LED-B3": pair(nikon, lib.load_filter("longpass-550")[1], "LED-B3", "C"),
        "D Sigma SDMerill, 530-580 notch, LED-B5": pair(sigma, made_filter("notch", 530, 580), "LED-B5", "D"),
    }


def coverage(result, key: str, floor: float) -> float:
    k_hat, sig = result.estimates[key], result.sigma[key]
    total = np.hypot(sig, floor * k_hat)
    ok = np.isfinite(k_hat) & np.isfinite(total)
    return float(np.mean(np.abs(k_hat[ok] - result.change) <= total[ok]))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--step", type=int, default=8, help="use every step-th spectrum of each half")
    args = ap.parse_args()
    spectra = xiao_spectra()
    halves = {"tuning": spectra[0::2][::args.step], "held-out": spectra[1::2][::args.step]}
    fits = {h: fit_reflectance(s) for h, s in halves.items()}
    configs = configurations()
    rows, floors = [], {}
    t_start = time.perf_counter()
    for cname, model in configs.items():
        half = "tuning" if cname.startswith("T") else "held-out"
        sp, fit = halves[half], fits[half]
        # the noise-free floor (model mismatch alone) of the per-texel and the joint estimators
        free = track_blood_change(sp, model, 0.5, roi=1, noise=0.0, fit=fit, joint=KEYS, mismatch_floor=0.0)
        if half == "tuning":  # calibrate the mismatch floor: 68.3th percentile of the floor error
            for key in KEYS:
                floors[key] = float(np.nanpercentile(np.abs(free.estimates[key] - 0.5) / 0.5, 68.27))
            print(f"mismatch floor calibrated on the tuning half: {floors}")
        row = {"config": cname, "spectra": half, "n": int(fit.valid.sum()),
               "floor": {k: free.median_error[k] for k in ("temporal", "temporal_joint", "shared_joint")},
               "cells": []}
        print(f"\n{cname} [{half}, {row['n']} spectra]; noise-free floor: "
              + ", ".join(f"{k} {v:.3f}" for k, v in row["floor"].items()))
        print(f"{'noise':>6} {'ROI':>4} | {'temporal':>8} {'t_joint':>8} {'s_joint':>8} {'three':>6} | "
              f"{'cov stat':>8} {'cov+floor':>9} (temporal_joint)")
        for noise in (0.005, 0.01):
            for roi in (25, 100, 400):
                r = track_blood_change(sp, model, 0.5, roi=roi, noise=noise, fit=fit, joint=KEYS, seed=roi,
                                       mismatch_floor=0.0)  # σ statistical; floors added below
                e = r.median_error
                cov = {k: {"stat": coverage(r, k, 0.0), "with_floor": coverage(r, k, floors[k])} for k in KEYS}
                row["cells"].append({"noise": noise, "roi": roi, "median_error": e, "coverage": cov})
                print(f"{noise:>6.3f} {roi:>4d} | {e['temporal']:>8.3f} {e['temporal_joint']:>8.3f} "
                      f"{e['shared_joint']:>8.3f} {e['three']:>6.3f} | {cov['temporal_joint']['stat']:>8.2f} "
                      f"{cov['temporal_joint']['with_floor']:>9.2f}  (shared {cov['shared_joint']['with_floor']:.2f})",
                      flush=True)
        rows.append(row)
    print(f"\n{time.perf_counter() - t_start:.0f} s")
    save("roi_estimate", {"step": args.step, "mismatch_floor": floors, "rows": rows})


if __name__ == "__main__":
    main()
