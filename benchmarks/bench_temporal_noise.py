"""What temporal fusion can buy on decoded footage: how correlated the errors are from flash to flash.

On the virtual rig (a ``studio synth`` session with its truth), for one take around its reference
flash r:

* **image**: the decoded frame's error against the truth's noise-free global-shutter frame of the
  same camera and flash (relative to the signal, gain-matched), for flashes r−1, r, r+1: the
  correlation of the errors between flashes at the same pixel, whole and in the matching's texture
  band (image minus its σ = 2 px Gaussian mean), and the error left in the mean of the three
  flashes relative to one flash (1/√3 = 0.577 if the errors were independent, 1 if identical);
* **depth**: each pair's depth error per flash (the studio matcher without the temporal prior,
  so that flashes are independent estimates), flashes r−2 … r+2: the correlation between
  consecutive flashes, and the median / 95th percentile |error| of one flash against the mean
  of 3 and 5 flashes at the same pixel — the ceiling of any depth-map fusion over that window
  (motion compensation can only approach it; the neutral take's head moves < 1 px per flash);
* **motion-compensated fusion** (a real method, not a ceiling): the neighbouring flashes'
  disparity maps warped into flash r by the optical flow between the rectified clear views
  (OpenCV's DIS flow, Kroeger et al. 2016, on the 8-bit tone-mapped luminance), averaged with
  flash r's per pixel (equal weights: the flashes' σ are alike), its depth error against flash
  r's truth, over 3 and 5 flashes.

    .venv/bin/python benchmarks/bench_temporal_noise.py SESSION_DIR TAKE [--out results.json]

Results are appended to ``benchmarks/results/temporal_noise.json`` (per session and take), with the
load average (the machine is shared).
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import cv2
import numpy as np


def image_correlation(dec, ref, take: str, cams=("cam1", "cam2", "cam3", "cam4")) -> dict:
    r = dec.truth.reference_flash(take)
    out = {}
    for cam in cams:
        res = {}
        for f in (r - 1, r, r + 1):
            a = dec.image(take, f, cam).mean(-1)
            b = ref.image(take, f, cam).mean(-1)
            m = b > 0.15 * b.max()
            g = np.median(a[m] / np.maximum(b[m], 1e-6))
            res[f] = ((a - g * b) / np.maximum(b, 1e-3), m)
        mm = res[r][1] & res[r - 1][1] & res[r + 1][1]

        def band(x):
            return x - cv2.GaussianBlur(x.astype(np.float32), (0, 0), 2)

        def corr(x, y):
            return round(float(np.corrcoef(x[mm], y[mm])[0, 1]), 3)

        e = [res[f][0] for f in (r - 1, r, r + 1)]
        out[cam] = {"corr_consecutive": [corr(e[0], e[1]), corr(e[1], e[2])], "corr_two_apart": corr(e[0], e[2]),
                    "corr_texture_band": [corr(band(e[0]), band(e[1])), corr(band(e[1]), band(e[2]))],
                    "relative_error_std": round(float(np.std(e[1][mm])), 4),
                    "mean_of_3_over_one": round(float(np.std(((e[0] + e[1] + e[2]) / 3)[mm]) / np.std(e[1][mm])), 3)}
        print(take, cam, out[cam], flush=True)
    return out


def depth_correlation(dec, take: str) -> dict:
    from studio.reconstruct.evaluate import disparity_errors, truth_view
    from studio.reconstruct.pipeline import ReconstructParams, Reconstructor
    from studio.reconstruct.stereo import StereoParams

    gt = dec.truth
    r = gt.reference_flash(take)
    rc = Reconstructor(dec, ReconstructParams(stereo=StereoParams(temporal_prior=False)))
    from studio.reconstruct.stereo import to_8bit
    from studio.reconstruct.subject import luminance

    seq = [f for f in (r - 2, r - 1, r, r + 1, r + 2) if f in dec.flashes(take)]
    errs = {k: [] for k in rc.pairs}
    disp = {k: [] for k in rc.pairs}
    views = {k: [] for k in rc.pairs}
    for f in seq:
        rc.reset()  # every flash from scratch: independent estimates
        res = rc.flash(take, f)
        for k, pr in res.pairs.items():
            left, right = gt.pair(k)
            e, face = disparity_errors(rc.rects[k], pr.disparity.disparity, truth_view(gt, take, left.id, f),
                                       truth_view(gt, take, right.id, f))
            errs[k].append(np.where(face, e, np.nan))
            disp[k].append(pr.disparity.disparity)
            views[k].append(to_8bit(luminance(np.maximum(rc.rects[k].remap(dec.image(take, f, left.id), "left"), 0))))
        print(take, "flash", f, "done", flush=True)
    out = {"flashes": seq}
    mid = len(seq) // 2
    dis = cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_MEDIUM)
    motion = {}
    for k in rc.pairs:
        left, right = gt.pair(k)
        tl, tr = truth_view(gt, take, left.id, seq[mid]), truth_view(gt, take, right.id, seq[mid])
        h, w = disp[k][mid].shape
        gx, gy = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
        warped, shift = [], []
        for n in range(len(seq)):
            if n == mid:
                warped.append(disp[k][mid])
                continue
            flow = dis.calc(views[k][mid], views[k][n], None)       # flash r's pixel → where it is in flash n
            shift.append(float(np.nanmedian(np.hypot(flow[..., 0], flow[..., 1])[np.isfinite(disp[k][mid])])))
            d = np.nan_to_num(disp[k][n], nan=-1e6).astype(np.float32)
            wd = cv2.remap(d, gx + flow[..., 0], gy + flow[..., 1], cv2.INTER_LINEAR, borderValue=-1e6)
            warped.append(np.where(wd > -1e5, wd, np.nan).astype(np.float32))
        W = np.stack(warped)
        e, face = disparity_errors(rc.rects[k], disp[k][mid], tl, tr)
        v = np.abs(e[face & np.isfinite(e)])
        fig = {"median_image_motion_px": round(float(np.median(shift)), 3),
               "median_one_face": round(float(np.median(v)), 3), "p95_one_face": round(float(np.percentile(v, 95)), 2)}
        for name, sl in (("mc3", slice(mid - 1, mid + 2)), ("mc5", slice(0, len(seq)))):
            with np.errstate(all="ignore"):
                fused = np.nanmean(W[sl], axis=0)
            e, face = disparity_errors(rc.rects[k], np.where(np.isfinite(disp[k][mid]), fused, np.nan), tl, tr)
            v = np.abs(e[face & np.isfinite(e)])
            fig[f"median_{name}"] = round(float(np.median(v)), 3)
            fig[f"p95_{name}"] = round(float(np.percentile(v, 95)), 2)
        motion[k] = fig
    for k, lst in errs.items():
        E = np.stack(lst)
        ok = np.isfinite(E).all(0)
        one = np.abs(E[mid][ok])
        m3 = np.abs(E[mid - 1:mid + 2].mean(0)[ok])
        m5 = np.abs(E.mean(0)[ok])
        out[f"pair{k}"] = {
            "corr_consecutive": round(float(np.corrcoef(E[mid - 1][ok], E[mid][ok])[0, 1]), 3),
            "corr_two_apart": round(float(np.corrcoef(E[mid - 2][ok], E[mid][ok])[0, 1]), 3),
            "median_one": round(float(np.median(one)), 3), "median_mean3": round(float(np.median(m3)), 3),
            "median_mean5": round(float(np.median(m5)), 3), "p95_one": round(float(np.percentile(one, 95)), 2),
            "p95_mean3": round(float(np.percentile(m3, 95)), 2), "p95_mean5": round(float(np.percentile(m5, 95)), 2),
            **motion[k]}
        print(take, f"pair {k}", out[f"pair{k}"], flush=True)
    return out


def main() -> None:
    from studio.reconstruct.truth_source import TruthSource

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("session_dir", help="a `studio synth --out` folder (session/ and truth/)")
    ap.add_argument("take")
    ap.add_argument("--role", default="", help="tuning / held out (recorded)")
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "temporal_noise.json"))
    a = ap.parse_args()
    dec = TruthSource(a.session_dir, images="decoded")
    ref = TruthSource(a.session_dir, images="reference")
    load0 = os.getloadavg()
    t0 = time.time()
    entry = {"session": str(a.session_dir), "take": a.take, "role": a.role, "when": time.strftime("%Y-%m-%dT%H:%M:%S"),
             "image": image_correlation(dec, ref, a.take), "depth": depth_correlation(dec, a.take),
             "seconds": round(time.time() - t0, 1), "load_average": [load0, os.getloadavg()]}
    out = Path(a.out)
    results = json.loads(out.read_text()) if out.exists() else []
    results = [r for r in results if (r["session"], r["take"]) != (entry["session"], entry["take"])] + [entry]
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(results, indent=1))
    dec.close()


if __name__ == "__main__":
    main()
