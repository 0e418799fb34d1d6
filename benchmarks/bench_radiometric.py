"""Radiometric calibration without RAW: response and tone-curve recovery, reprojection ΔE2000, speed.

Data: chart patches of the ColorChecker 24 (Ohta spectra) and the SG-like 140 set
(:mod:`studio.core.charts`) under the rig's LED light (164 patches; the multispectral radiance is
reflectance × light). Cameras: the virtual rig's 8 cameras for each seed (perturbed measured
responses, bandpass filter on the right camera of every pair, BT.709-like tone curves with
pedestal and knee, per-channel gains), and the three measured cameras of colour-science, each
left out of its own prior. Patch noise: 1 % multiplicative on the camera's linear value, then the
true tone curve, then 0.3/255 code noise (frame averaging leaves little quantisation).

Issue targets (issue 5 §2): responses within 3 % mean relative full-scale RMSE; median held-out
reprojection ΔE2000 ≤ 1; tone curve within 1 % in linear value; 8 cameras in ≤ 10 s on 2 cores.

Definitions:
* response RMSE — per channel, RMSE over the 33 bands of the estimate minus the truth, both scaled
  so that a white diffuser reads 1, divided by the true curve's maximum; mean over channels and
  cameras (``studio.core.radiometric.relative_full_scale_rmse``);
* held-out ΔE2000 — CIEDE2000 between each patch's captured linear value and its prediction by a
  fit that did not see it (10-fold), both taken to XYZ by the 3 × 3 matrix that maps the captured
  values to the patches' true XYZ (CIE 1931 2°, under the light), then L*a*b* relative to the white
  diffuser (``studio.core.radiometric.reprojection_delta_e``). The noise floor is the same ΔE
  between the captured values and the noise-free truth: no estimate can be expected to go below it.
  "vs truth": the held-out prediction against the noise-free value instead (the model's error
  alone; benchmark only, it needs the ground truth). On filtered cameras the 3 × 3 matrix from
  band-passed RGB to XYZ is ill-conditioned and amplifies every error: their ΔE is reported apart;
* tone-curve error — per camera and channel, the max (and RMS) over the codes the chart gave that
  channel of |decoded − true| pixel value, in units of the white diffuser (pixel convention:
  white = 1); statistics over cameras × channels.

Modes: "RAW" estimates from the true linear values (what a RAW camera would give, thesis §4.4);
"no RAW" is the joint tone/response solve from codes (:func:`studio.core.tone_curve.calibrate_camera_response`).

Run: python benchmarks/bench_radiometric.py [--seeds 3]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from _common import best_of, save
from studio.core import library
from studio.core.radiometric import METHODS, estimate_response, relative_full_scale_rmse, reprojection_delta_e
from studio.core.response_prior import known_camera_responses
from studio.core.tone_curve import calibrate_camera_response, neutral_mask
from studio.synth.cameras import make_rig_layout
from studio.core.charts import chart

NOISE = 0.01
CODE_NOISE = 0.3 / 255


def chart_radiance(light: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    refl = np.vstack([chart("colorchecker24").spectra, chart("sg140").spectra])
    neutral = neutral_mask(refl)
    return refl * light[None, :], neutral


def observe(camera, radiance, light, rng):
    """(pixel-convention truth, noisy linear camera values, codes) of the chart for a camera."""
    rho = radiance @ camera.response / (light @ camera.response)
    lin = camera.gains * rho * (1.0 + NOISE * rng.standard_normal(rho.shape))
    codes = np.clip(camera.tone.encode(lin) + CODE_NOISE * rng.standard_normal(rho.shape), 0.0, 1.0)
    return rho, lin, codes


def virtual_cameras(seeds: list[int]):
    """Yield (rig, camera, light, filter transmittance or None, radiance, neutral, codes of the
    observation: (rho, lin, codes)) for every camera of the virtual rigs of ``seeds``; each rig's
    noise stream is seeded by its seed, so every benchmark sees the same observations."""
    for seed in seeds:
        rig = make_rig_layout(320, 240, seed=seed)
        light = library.illuminant(rig.illuminant)
        _, trans = library.load_filter(rig.filter_name)
        radiance, neutral = chart_radiance(light)
        rng = np.random.default_rng([seed, 5])
        for cam in rig.cameras:
            yield (rig, cam, light, trans if cam.filter_name else None, radiance, neutral,
                   observe(cam, radiance, light, rng))


def _stats(values) -> dict:
    v = np.asarray(values, dtype=float).ravel()
    return {"mean": float(v.mean()), "median": float(np.median(v)), "p95": float(np.percentile(v, 95)),
            "max": float(v.max())}


def rig_benchmark(seeds: list[int]) -> dict:
    def de_lists():
        return {"clear": [], "filtered": []}

    out = {m: {"raw": {"rmse": [], "de": de_lists(), "de_truth": de_lists()},
               "noraw": {"rmse": [], "de": de_lists(), "de_truth": de_lists(), "tone": [], "tone_rms": []}}
           for m in METHODS}
    floor = {"clear": [], "filtered": []}
    for rig, cam, light, t, radiance, neutral, (rho, lin, codes) in virtual_cameras(seeds):
        kind = "filtered" if cam.filter_name else "clear"
        floor[kind].append(reprojection_delta_e(lin / cam.gains, rho, radiance, light))
        # each channel judged over the codes the chart gave it (outside them it is extrapolated)
        v = np.linspace(codes.min(axis=0), codes.max(axis=0), 400)            # (400, 3)
        true_decode = cam.tone.decode(v) / cam.gains[None, :]
        for m in METHODS:
            raw = estimate_response(radiance, lin, method=m, transmittance=t)
            out[m]["raw"]["rmse"].append(relative_full_scale_rmse(raw.curves, cam.response, light))
            out[m]["raw"]["de"][kind].append(reprojection_delta_e(lin, raw.heldout, radiance, light))
            out[m]["raw"]["de_truth"][kind].append(reprojection_delta_e(cam.gains * rho, raw.heldout,
                                                                        radiance, light))
            res = calibrate_camera_response(radiance, codes, neutral, light, transmittance=t, method=m)
            out[m]["noraw"]["rmse"].append(relative_full_scale_rmse(res.response.curves, cam.response, light))
            out[m]["noraw"]["de"][kind].append(reprojection_delta_e(res.linear, res.response.heldout,
                                                                    radiance, light))
            out[m]["noraw"]["de_truth"][kind].append(reprojection_delta_e(rho, res.response.heldout,
                                                                          radiance, light))
            err = np.abs(res.tone.decode(v) - true_decode)
            out[m]["noraw"]["tone"].append(err.max(axis=0))
            out[m]["noraw"]["tone_rms"].append(np.sqrt(np.mean(err ** 2, axis=0)))
    summary = {"cameras": 8 * len(seeds), "seeds": seeds,
               "noise_floor_delta_e": {k: _stats(v) for k, v in floor.items()}}
    for m in METHODS:
        s = {}
        for mode in ("raw", "noraw"):
            r = out[m][mode]
            s[mode] = {"response_rmse": _stats(np.array(r["rmse"]).mean(axis=1)) | {
                           "mean_over_channels_and_cameras": float(np.mean(r["rmse"]))},
                       "heldout_delta_e2000": {k: _stats(v) for k, v in r["de"].items()},
                       "heldout_delta_e2000_vs_truth": {k: _stats(v) for k, v in r["de_truth"].items()}}
            if mode == "noraw":
                s[mode]["tone_max_abs_error"] = _stats(r["tone"])
                s[mode]["tone_rms_error"] = _stats(r["tone_rms"])
        summary[m] = s
    return summary


def rig_without_base_camera(seeds: list[int]) -> dict:
    """The prior method with the rig's base camera (the measured camera every virtual camera is a
    perturbed copy of) left out of the prior: the honest case for a camera model the prior has
    never seen."""
    raw, noraw = [], []
    for rig, cam, light, t, radiance, neutral, (_, lin, codes) in virtual_cameras(seeds):
        ex = (rig.base_camera,)
        est = estimate_response(radiance, lin, transmittance=t, prior_exclude=ex, heldout=False)
        raw.append(relative_full_scale_rmse(est.curves, cam.response, light))
        res = calibrate_camera_response(radiance, codes, neutral, light, transmittance=t, prior_exclude=ex)
        noraw.append(relative_full_scale_rmse(res.response.curves, cam.response, light))
    return {"excluded": rig.base_camera,
            "raw": _stats(np.mean(raw, axis=1)) | {"mean_over_channels_and_cameras": float(np.mean(raw))},
            "noraw": _stats(np.mean(noraw, axis=1)) | {"mean_over_channels_and_cameras": float(np.mean(noraw))}}


def measured_cameras_benchmark() -> dict:
    light = library.illuminant(library.DEFAULT_ILLUMINANT)
    radiance, _ = chart_radiance(light)
    rng = np.random.default_rng(17)
    out = {}
    for name, truth in known_camera_responses().items():
        y = radiance @ truth
        y = y * (1.0 + NOISE * rng.standard_normal(y.shape))
        out[name] = {}
        for m in METHODS:
            est = estimate_response(radiance, y, method=m, prior_exclude=(name,))
            de = reprojection_delta_e(y, est.heldout, radiance, light)
            out[name][m] = {"response_rmse": relative_full_scale_rmse(est.curves, truth, light).tolist(),
                            "heldout_delta_e2000_median": float(np.median(de)),
                            "alpha": est.alpha, "beta": est.beta}
    return out


def timing(seed: int) -> dict:
    rig = make_rig_layout(320, 240, seed=seed)
    light = library.illuminant(rig.illuminant)
    _, trans = library.load_filter(rig.filter_name)
    radiance, neutral = chart_radiance(light)
    rng = np.random.default_rng(seed)
    jobs = [(observe(c, radiance, light, rng)[2], trans if c.filter_name else None) for c in rig.cameras]

    def run():
        return [calibrate_camera_response(radiance, codes, neutral, light, transmittance=t) for codes, t in jobs]

    seconds, results = best_of(run, repeat=3)
    return {"session_8_cameras_s": seconds, "per_camera_s": seconds / len(jobs),
            "iterations": [r.iterations for r in results]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seeds", type=int, default=3, help="virtual rigs (8 cameras each)")
    args = ap.parse_args()
    t0 = time.perf_counter()
    results = {"noise": {"patch_relative": NOISE, "code": CODE_NOISE}, "patches": 164,
               "timing": timing(seed=1), "rig": rig_benchmark(list(range(1, args.seeds + 1))),
               "rig_prior_without_base_camera": rig_without_base_camera(list(range(1, args.seeds + 1))),
               "measured_cameras": measured_cameras_benchmark()}
    rig = results["rig"]
    print(f"{rig['cameras']} virtual cameras, 164 patches, {NOISE:.0%} patch noise")
    print("no-RAW ΔE2000 held-out, median/p95: vs captured (vs noise-free truth)")
    print(f"{'method':9s} {'RAW rmse':>9s} {'noRAW rmse':>11s} {'ΔE clear':>20s} {'ΔE filtered':>20s} "
          f"{'tone max/p95':>13s}")
    for m in METHODS:
        raw, nr = rig[m]["raw"], rig[m]["noraw"]
        de, dt = nr["heldout_delta_e2000"], nr["heldout_delta_e2000_vs_truth"]
        cols = [f"{de[k]['median']:.2f}/{de[k]['p95']:.2f} ({dt[k]['median']:.2f}/{dt[k]['p95']:.2f})"
                for k in ("clear", "filtered")]
        tone = nr["tone_max_abs_error"]
        print(f"{m:9s} {raw['response_rmse']['mean_over_channels_and_cameras']:9.2%} "
              f"{nr['response_rmse']['mean_over_channels_and_cameras']:11.2%} {cols[0]:>20s} {cols[1]:>20s} "
              f"{tone['max']:6.2%}/{tone['p95']:.2%}")
    fl = rig["noise_floor_delta_e"]
    print(f"noise floor ΔE (captured vs noise-free): clear {fl['clear']['median']:.2f}/{fl['clear']['p95']:.2f}, "
          f"filtered {fl['filtered']['median']:.2f}/{fl['filtered']['p95']:.2f}")
    wb = results["rig_prior_without_base_camera"]
    print(f"prior without {wb['excluded']} (the rig's base camera): RAW "
          f"{wb['raw']['mean_over_channels_and_cameras']:.2%} (worst {wb['raw']['max']:.2%}), no RAW "
          f"{wb['noraw']['mean_over_channels_and_cameras']:.2%} (worst {wb['noraw']['max']:.2%})")
    print("measured cameras, each left out of its prior (RAW, 1 % noise):")
    for name, r in results["measured_cameras"].items():
        print(f"{name:22s} " + "  ".join(f"{m} {np.mean(r[m]['response_rmse']):6.2%}" for m in METHODS))
    tm = results["timing"]
    print(f"8 cameras calibrated (no RAW, prior) in {tm['session_8_cameras_s']:.2f} s "
          f"({tm['per_camera_s']:.2f} s each); benchmark {time.perf_counter() - t0:.0f} s")
    save("radiometric", results)


if __name__ == "__main__":
    main()
