"""Test data for the calibration review panel: a session whose eight cameras were "calibrated"
from the virtual rig's truth, and a test stand-in for the pipeline's re-solve.

The calibrations are built as the pipeline would store them: patch radiance = chart reflectance ×
the rig's illuminant, linear values = radiance through each virtual camera's true response and
white balance, code values = the camera's true tone curve of those plus noise; then the code
values are linearised with the *fitted* tone curve and a response is fitted to them.
``BAD_CAMERA`` is deliberately bad: it was linearised with a wrong tone curve instead of its
own (a badly fitted one), and four of its patches are corrupted (glare), so its badges fail and outliers show.

:func:`stand_in_resolve` is **a test stand-in** for ``studio.calibration.pipeline.resolve`` (not
written yet when these tests were): a non-negative, smoothness-regularised least-squares fit of
the used patches' linear values on their radiance, with 6-fold cross-validated (held-out)
predictions and ΔE2000 computed as if camera RGB were linear sRGB. It really re-fits, so the
panel's tests see statistics move when a patch is excluded.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from studio.calibration import store
from studio.calibration.result import CameraCalibration, PatchTable, Review, Thresholds
from studio.core import library
from studio.core.spectra import WAVELENGTHS

BAD_CAMERA = "cam6"
CORRUPTED = ["colorchecker24/orange", "colorchecker24/cyan", "sg140/patch9", "sg140/patch120"]
W, H = 320, 240
#: where the chart is in the test chart video of cam1 (TL, TR, BR, BL; image px)
CHART_CORNERS = np.array([[52.0, 38.0], [268.0, 50.0], [262.0, 204.0], [58.0, 196.0]])

_SRGB_TO_XYZ = np.array([[0.4124, 0.3576, 0.1805], [0.2126, 0.7152, 0.0722], [0.0193, 0.1192, 0.9505]])


def delta_e(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """ΔE2000 between linear camera RGB rows, read as linear sRGB (white = 1)."""
    import colour

    def lab(rgb):
        return colour.XYZ_to_Lab(np.clip(rgb, 0, None) @ _SRGB_TO_XYZ.T)

    return np.asarray(colour.delta_E(lab(a), lab(b), method="CIE 2000"), float)


def _second_difference(n: int) -> np.ndarray:
    d = np.zeros((n - 2, n))
    for i in range(n - 2):
        d[i, i:i + 3] = (1.0, -2.0, 1.0)
    return d


def _fit(radiance: np.ndarray, observed: np.ndarray, alpha: float):
    """Per channel: min |A c − y|² + α·s·|D c|², c ≥ 0 (s scales α to the data); returns curves
    (33, 3) and the normal matrix's inverse for the uncertainty."""
    from scipy.optimize import nnls

    scale = np.trace(radiance.T @ radiance) / radiance.shape[1]
    d = _second_difference(radiance.shape[1]) * np.sqrt(alpha * scale)
    a = np.vstack([radiance, d])
    curves = np.stack([nnls(a, np.concatenate([observed[:, c], np.zeros(len(d))]))[0] for c in range(3)], 1)
    return curves, np.linalg.inv(a.T @ a)


def stand_in_resolve(cal: CameraCalibration, excluded: list[str]) -> CameraCalibration:
    """TEST STAND-IN for the pipeline's ``resolve``: re-fit ``cal`` without ``excluded`` patches."""
    p = cal.patches
    excluded = sorted(set(excluded))
    flags = ["excluded" if p.key(i) in excluded else ("ok" if f in ("ok", "outlier", "excluded") else f)
             for i, f in enumerate(p.flag)]
    used = np.array([f == "ok" for f in flags])
    idx = np.flatnonzero(used)
    curves, normal_inv = _fit(p.radiance[used], p.observed[used], cal.alpha)
    predicted = p.radiance @ curves
    heldout = predicted.copy()
    for fold in range(6):   # cross-validation: each used patch predicted by a fit without it
        test = idx[fold::6]
        train = np.setdiff1d(idx, test)
        c_fold, _ = _fit(p.radiance[train], p.observed[train], cal.alpha)
        heldout[test] = p.radiance[test] @ c_fold
    de, de_held = delta_e(p.observed, predicted), delta_e(p.observed, heldout)
    outlier_de = Thresholds().outlier_de
    flags = ["outlier" if u and d > outlier_de else f for f, u, d in zip(flags, used, de_held)]
    sigma = (p.observed[used] - predicted[used]).std(axis=0)
    uncertainty = np.sqrt(np.diag(normal_inv))[:, None] * sigma[None, :]
    stats = {**cal.stats, "heldout_median_de": float(np.median(de_held[used])),
             "heldout_p95_de": float(np.percentile(de_held[used], 95)),
             "median_de": float(np.median(de[used])),
             "rms": float(np.sqrt(np.mean((p.observed[used] - predicted[used]) ** 2))),
             "response_uncertainty": float(np.median(uncertainty / curves.max(axis=0))),
             "patches_used": float(used.sum())}
    patches = PatchTable(p.chart, p.name, p.code, p.observed, predicted, heldout, de, de_held, flags,
                         p.radiance, p.neutral)
    return dataclasses.replace(cal, curves=curves, uncertainty=uncertainty, patches=patches, stats=stats,
                               excluded=excluded,
                               provenance={**cal.provenance, "resolved_by": "test stand-in (NNLS)"})


def _camera_calibration(cam, illuminant: np.ndarray, rng: np.random.Generator, bad: bool) -> CameraCalibration:
    from studio.synth.charts import chart

    charts = [chart("colorchecker24"), chart("sg140")]
    reflectance = np.vstack([c.spectra for c in charts])
    names = [n for c in charts for n in c.patch_names]
    chart_of = [c.name for c in charts for _ in c.patch_names]
    radiance = reflectance * illuminant[None, :]
    white = (illuminant @ cam.response) * cam.wb_gain
    truth = radiance @ cam.response * cam.wb_gain / white.max() * 0.88   # white ≈ 0.88 of full scale
    code = cam.tone.encode(truth) + rng.normal(0, 0.0015, truth.shape)
    keys = [f"{c}/{n}" for c, n in zip(chart_of, names)]
    if bad:   # glare on four patches
        for k in CORRUPTED:
            code[keys.index(k)] += (0.10, 0.04, -0.06)
    code = np.clip(code, 0, 1)
    fitted_tone = _wrong_tone(cam.tone) if bad else cam.tone
    observed = fitted_tone.decode(code)
    flags = ["saturated" if c.max() > 0.985 else ("dark" if o.max() < 0.004 else "ok")
             for c, o in zip(code, observed)]
    neutral = reflectance.std(axis=1) / np.maximum(reflectance.mean(axis=1), 1e-6) < 0.08
    # the tone curve's samples: neutral patches' code against the linear value their known
    # reflectance implies (the pipeline's anchors)
    s_code, s_lin = code[neutral], truth[neutral]
    tone_rms = float(np.sqrt(np.mean((fitted_tone.decode(s_code) - s_lin) ** 2)))
    j = len(names)
    patches = PatchTable(chart_of, names, code, observed, observed, observed, np.zeros(j), np.zeros(j),
                         flags, radiance, neutral)
    cal = CameraCalibration(
        cam.id, WAVELENGTHS, np.zeros((33, 3)), np.zeros((33, 3)), alpha=0.05, method="test stand-in NNLS",
        tone=fitted_tone.to_dict(), tone_samples={"code": s_code.tolist(), "linear": s_lin.tolist()},
        patches=patches,
        detections={"colorchecker24": {"method": "mcc", "corners": CHART_CORNERS.tolist(), "cost": 0.02},
                    "sg140": {"method": "manual" if bad else "mcc", "cost": 0.05}},
        stats={"tone_rms": tone_rms},
        provenance={"inputs": {"charts": ["colorchecker24", "sg140"]}, "versions": {"studio": "test"},
                    "parameters": {"alpha": 0.05, "folds": 6}})
    cal = stand_in_resolve(cal, [])
    cal.baselines = {"tikhonov": {"heldout_median_de": cal.stats["heldout_median_de"] * 1.6,
                                  "heldout_p95_de": cal.stats["heldout_p95_de"] * 1.8},
                     "pseudo-inverse": {"heldout_median_de": cal.stats["heldout_median_de"] * 4.0,
                                        "heldout_p95_de": cal.stats["heldout_p95_de"] * 5.0}}
    return cal


def _wrong_tone(true):
    """A tone curve fitted badly (as from an under-exposed neutral ramp): it maps each code to
    the true linear value raised to 1.2, up to 4 % of full scale off at mid-grey."""
    from studio.session.transfer import ToneCurve

    x = np.linspace(0.0, 1.0, 1024)
    return ToneCurve.from_table(true.encode(x ** 1.2) + np.linspace(0, 1e-6, x.size), "camcorder (refit)")


def _chart_video(path: Path, cam, illuminant: np.ndarray) -> None:
    """Three frames of the ColorChecker filmed by ``cam`` with the chart at :data:`CHART_CORNERS`."""
    import cv2

    from studio.session import VideoWriter
    from studio.synth.charts import chart
    from studio.synth.scenes import chart_texture

    tex = chart_texture(chart("colorchecker24"), cam, illuminant, px_per_mm=1.0)
    h, w = tex.shape[:2]
    src = np.float32([[0, 0], [w, 0], [w, h], [0, h]])
    m = cv2.getPerspectiveTransform(src, CHART_CORNERS.astype(np.float32))
    frame = cv2.warpPerspective(tex * 0.85, m, (W, H), borderValue=(0.18, 0.17, 0.16))
    frame = np.clip(cam.tone.encode(frame) * 255 + 0.5, 0, 255).astype(np.uint8)
    with VideoWriter(path, W, H, 29.97, crf=16) as writer:
        for _ in range(3):
            writer.write(frame)


def make_calibrated_session(root: Path, seed: int = 5) -> Path:
    """A session folder with the virtual rig's eight cameras, each with a stored calibration."""
    from studio.session import Calibration, Camera, ChartCapture, Light, Manifest, Rig, Session, Video
    from studio.synth.cameras import make_rig_layout

    layout = make_rig_layout(W, H, seed=seed)
    illuminant = library.illuminant(layout.illuminant)
    cams = [Camera(c.id, c.number, c.pair, c.side, c.filter_name, c.model, (W, H), 29.97)
            for c in layout.cameras]
    rig = Rig("virtual rig", 29.97, cams, [Light(1, "key", layout.illuminant)])
    videos = {}
    for cid in ("cam1", BAD_CAMERA):
        rel = f"calibration/charts/colorchecker24/{cid}.mp4"
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        _chart_video(root / rel, layout.camera(cid), illuminant)
        videos[cid] = Video(rel, 3)
    session = Session.create(root, Manifest("calibration review test", rig,
                                            calibration=Calibration([ChartCapture("colorchecker24", videos)]),
                                            source={"kind": "synthetic", "seed": seed}))
    rng = np.random.default_rng(seed)
    for cam in layout.cameras:
        store.save_calibration(session, _camera_calibration(cam, illuminant, rng, cam.id == BAD_CAMERA))
    return root


def mark_reviewed(root: Path) -> None:
    """Give one camera an earlier decision (as a supervisor would have left it)."""
    store.set_review(root, "cam1", Review("accepted").status, "earlier reviewer", "looked fine")
