"""The radiometric calibration of a session's cameras, from chart footage to stored calibrations.

Per session (thesis ch. 4, §5.5):

1. the multispectral capture of each chart gives every patch's spectral radiance (33 bands,
   relative units) and the light's spectrum (:mod:`studio.calibration.multispectral`);
2. per camera, each chart's footage is averaged over frames, the chart found (OpenCV ``mcc``, or
   the corners the supervisor clicked, which win) and every patch sampled
   (:mod:`studio.calibration.frames`, ``detection``, ``sampling``);
3. the camera's tone curve and RGB spectral response are estimated jointly from the patches' code
   values and radiance (:func:`studio.core.tone_curve.calibrate_camera_response`, with the
   known-camera prior and, for a filtered camera, its filter's transmittance), with the plain
   pseudo-inverse and Tikhonov estimators run beside it as baselines;
4. the result — curves, uncertainty, tone curve, the patch table with held-out reprojection ΔE2000,
   detections, statistics, provenance — is stored per camera (:mod:`studio.calibration.store`);
   a camera that fails (no chart found, no footage) gets an error naming it and what to do, and
   nothing already stored for it or any other camera is touched.

:func:`resolve` re-fits a stored calibration with a different set of excluded patches, from the
stored codes and radiance (no re-measurement: the review panel's "exclude and re-solve").
:func:`pair_model` builds a stereo pair's six-primary model from its two calibrations.
"""

from __future__ import annotations

import datetime as _dt
import time
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from studio import __version__
from studio.calibration import store
from studio.calibration.errors import CalibrationInputError
from studio.engine.jobs import Cancelled
from studio.session.video import VideoError
from studio.calibration.result import CameraCalibration, PatchTable, Review, Thresholds, relative_error
from studio.core import library
from studio.core.radiometric import estimate_response, reprojection_delta_e
from studio.core.spectra import WAVELENGTHS
from studio.engine.progress import CancelOnly, as_progress
from studio.session.session import Session

__all__ = ["CalibrationOptions", "PatchData", "SessionCalibration", "calibrate_session",
           "calibrate_camera", "measure_radiance", "measure_patches", "solve", "resolve", "patch_data",
           "pair_model", "BASELINES"]

#: Cameras measured and fitted at once: decoding (PyAV), detection (OpenCV) and the fits
#: (NumPy/SciPy) release the GIL for most of their time, so threads use the cores.
WORKERS = 2
#: Estimators run beside the chosen one on the same linearised values (thesis §4.3 baselines).
BASELINES = ("pinv", "tikhonov")


@dataclass
class CalibrationOptions:
    """What to calibrate from and how.

    charts : chart names to use (those the session filmed; default both the studio knows).
    frames : chart frames averaged per camera (None: all).
    method : response estimator (:data:`studio.core.radiometric.METHODS`).
    folds : cross-validation folds of the held-out predictions.
    thresholds : the supervisor's thresholds (outlier flagging uses ``outlier_de``).
    """

    charts: tuple[str, ...] = ("colorchecker24", "sg140")
    frames: int | None = None
    method: str = "prior"
    folds: int = 10
    thresholds: Thresholds = field(default_factory=Thresholds)

    def to_dict(self) -> dict[str, Any]:
        return {"charts": list(self.charts), "frames": self.frames, "method": self.method,
                "folds": self.folds, "thresholds": self.thresholds.to_dict()}


@dataclass
class PatchData:
    """One camera's measured patches over all charts (J patches): the fit's input."""

    chart: list[str]
    name: list[str]
    code: np.ndarray            # (J, 3) mean code values in [0, 1]
    radiance: np.ndarray        # (J, 33) relative spectral radiance
    flag: list[str]             # measurement flags: ok | saturated | dark | outside
    neutral: np.ndarray         # (J,) bool: spectrally flat patches (tone-curve anchors)
    detections: dict[str, dict] = field(default_factory=dict)


@dataclass
class SessionCalibration:
    """What :func:`calibrate_session` did: calibrations made, errors per camera, the light."""

    calibrations: dict[str, CameraCalibration]
    errors: dict[str, str]
    light: np.ndarray
    seconds: float = 0.0

    def summary_rows(self) -> list[dict[str, Any]]:
        """One row per camera (calibrated or failed) for tables and JSON."""
        rows = []
        for cam, cal in self.calibrations.items():
            s = cal.stats
            rows.append({"camera": cam, "status": "calibrated", "method": cal.method,
                         "patches": int(cal.patches.used.sum()),
                         **{k: round(float(s[k]), 4) for k in (*Thresholds.CHECKS, "colourimetric") if k in s}})
        rows += [{"camera": cam, "status": "failed", "error": err} for cam, err in self.errors.items()]
        return rows


def measure_radiance(ctx, session: Session, charts: tuple[str, ...]):
    """Per chart the multispectral patch radiance, in units of the white diffuser; and the light.

    Returns ({chart: PatchRadiance with ``radiance`` rescaled}, light (33,), 1 at 560 nm). Each
    chart's radiance is divided by its own white level (the scale at which its light-coloured
    neutral patches read their known reflectance), so that charts captured at different
    multispectral exposures or distances agree: the cameras film them under the same panels,
    where a patch's camera value depends on reflectance × light only. The light is the median of
    the charts' (they share the panels). Charts without a multispectral capture raise
    :class:`~studio.calibration.errors.MultispectralDataError` naming them.
    """
    from studio.calibration.multispectral import measure_multispectral
    from studio.core.charts import chart as get_chart

    _import_before_threads()
    out = {}
    with ThreadPoolExecutor(max_workers=max(1, min(WORKERS, len(charts)))) as pool:   # charts at once
        measured = list(pool.map(lambda name: measure_multispectral(session, name, ctx=CancelOnly(ctx)), charts))
    for name, r in zip(charts, measured):
        refl = get_chart(name).spectra[r.light_patches]
        level = float(np.median(np.mean(r.radiance[r.light_patches] / (refl * r.light[None, :]), axis=1)))
        out[name] = replace(r, radiance=r.radiance / level, std=r.std / level)
    light = np.median([r.light for r in out.values()], axis=0)
    return out, light


def measure_patches(ctx, session: Session, camera: str, radiance: dict, options: CalibrationOptions,
                    manual: dict[str, np.ndarray] | None = None) -> tuple[PatchData, dict[str, str]]:
    """Average, detect and sample every chart filmed by ``camera``.

    Returns the patches of the charts that worked and, per chart that did not, its error message
    (the camera fails only if no chart worked).
    """
    from studio.calibration.measure import measure_camera
    from studio.core.tone_curve import neutral_mask
    from studio.core.charts import chart as get_chart

    charts, names, codes, rads, flags, neutral, detections, problems = [], [], [], [], [], [], {}, {}
    for i, name in enumerate(options.charts):
        sub = as_progress(ctx).subrange(i / len(options.charts), (i + 1) / len(options.charts))
        try:
            m = measure_camera(session, camera, name, manual=(manual or {}).get(name),
                               n_frames=options.frames, ctx=sub)
        except CalibrationInputError as exc:
            problems[name] = str(exc)
            continue
        ch = get_chart(name)
        rad = radiance[name]
        charts += [name] * len(ch.patch_names)
        names += list(ch.patch_names)
        codes.append(m.codes)
        rads.append(rad.radiance)
        # a patch the multispectral capture could not measure is as unusable as one the camera
        # could not: the camera's flag first, then the radiance's
        flags += [mf if mf != "ok" else rf for mf, rf in zip(m.flags, rad.flags)]
        neutral.append(neutral_mask(ch.spectra))
        detections[name] = m.detection.to_dict()
    if not codes:
        raise CalibrationInputError(f"camera {camera}: no usable chart — " + "; ".join(problems.values()))
    data = PatchData(charts, names, np.concatenate(codes), np.concatenate(rads), flags,
                     np.concatenate(neutral), detections)
    return data, problems


def _transmittance(filter_name: str | None) -> np.ndarray | None:
    if not filter_name:
        return None
    return library.load_filter(filter_name)[1]


def _response_uncertainty(curves: np.ndarray, uncertainty: np.ndarray) -> float:
    """Median over channels of the RMS 1σ over the bands where the channel sees (≥ 5 % of its
    peak), as a fraction of its peak — blocked bands of a filtered camera would dilute it."""
    out = []
    for c in range(curves.shape[1]):
        peak = max(float(curves[:, c].max()), 1e-12)
        seen = curves[:, c] >= 0.05 * peak
        out.append(float(np.sqrt(np.mean(uncertainty[seen, c] ** 2))) / peak)
    return float(np.median(out))


def _stats(observed, predicted, heldout, de, de_h, used, neutral_err, uncertainty, curves,
           colourimetric: bool) -> dict:
    rel = relative_error(observed[used], heldout[used])
    return {"median_de": float(np.median(de[used])), "heldout_median_de": float(np.median(de_h[used])),
            "heldout_p95_de": float(np.percentile(de_h[used], 95)), "heldout_max_de": float(de_h[used].max()),
            "heldout_rel_median": float(np.median(rel)), "heldout_rel_p95": float(np.percentile(rel, 95)),
            "rms": float(np.sqrt(np.mean((observed[used] - predicted[used]) ** 2))),
            "heldout_rms": float(np.sqrt(np.mean((observed[used] - heldout[used]) ** 2))),
            "tone_rms": float(np.sqrt(np.mean(neutral_err ** 2))),
            "response_uncertainty": _response_uncertainty(curves, uncertainty),
            "patches_used": int(used.sum()), "colourimetric": float(colourimetric)}


def solve(camera: str, data: PatchData, light: np.ndarray, *, filter_name: str | None = None,
          options: CalibrationOptions | None = None, excluded: list[str] = (),
          provenance: dict | None = None) -> CameraCalibration:
    """Fit tone curve and response to measured patches (no I/O); see the module docstring.

    ``data.radiance`` is in units of the white diffuser (:func:`measure_radiance`), so ``light``
    (33,) is also the white diffuser's radiance. ``excluded``: patch keys ``chart/name`` the
    supervisor left out. Patches flagged by the measurement (saturated, dark, outside) are always
    left out. Statistics: ΔE2000 of captured vs reconstructed colours (fitted and held out,
    :func:`studio.core.radiometric.reprojection_delta_e`); ``tone_rms``, the RMS over neutral
    patches and channels of decoded value − known reflectance (pixel units: a white reads 1);
    ``response_uncertainty``, the median over bands of σ / the channel's peak.
    """
    from studio.core.tone_curve import calibrate_camera_response

    options = options or CalibrationOptions()
    keys = [f"{c}/{n}" for c, n in zip(data.chart, data.name)]
    unknown = sorted(set(excluded) - set(keys))
    if unknown:
        raise ValueError(f"camera {camera}: cannot exclude unknown patches {unknown}")
    flag = ["excluded" if k in excluded and f == "ok" else f for k, f in zip(keys, data.flag)]
    used = np.array([f == "ok" for f in flag])
    if used.sum() < 8:
        raise CalibrationInputError(f"camera {camera}: only {int(used.sum())} usable patches (need ≥ 8); "
                                    "bring excluded patches back or re-film the charts")
    transmittance = _transmittance(filter_name)
    try:
        joint = calibrate_camera_response(data.radiance[used], data.code[used], data.neutral[used], light,
                                          transmittance=transmittance, method=options.method,
                                          folds=options.folds)
    except ValueError as exc:   # too few neutral patches, clipped codes: the camera's inputs
        raise CalibrationInputError(f"camera {camera}: {exc}") from None
    est = joint.response
    observed = joint.tone.decode(data.code)       # every patch, used or not, through the curves
    predicted = data.radiance @ est.curves
    heldout = predicted.copy()
    heldout[used] = est.heldout
    de = np.full(len(keys), np.nan)
    de_h = np.full(len(keys), np.nan)
    de[used] = reprojection_delta_e(observed[used], predicted[used], data.radiance[used], light)
    de_h[used] = reprojection_delta_e(observed[used], heldout[used], data.radiance[used], light)
    nu = used & data.neutral
    reflectance = data.radiance[nu] @ light / float(light @ light)
    colourimetric = not filter_name
    stats = _stats(observed, predicted, heldout, de, de_h, used, observed[nu] - reflectance[:, None],
                   est.uncertainty, est.curves, colourimetric)
    baselines = {}
    for name in BASELINES:   # the same linearised values, the plain estimators
        b = estimate_response(data.radiance[used], observed[used], method=name,
                              transmittance=transmittance, folds=options.folds)
        bd = reprojection_delta_e(observed[used], b.heldout, data.radiance[used], light)
        baselines[name] = {"heldout_median_de": float(np.median(bd)),
                           "heldout_p95_de": float(np.percentile(bd, 95)),
                           "heldout_rel_median": float(np.median(relative_error(observed[used], b.heldout))),
                           "heldout_rms": float(np.sqrt(np.mean((observed[used] - b.heldout) ** 2)))}
    prov = {**(provenance or {}), "filter": filter_name, "light": np.asarray(light).tolist(),
            "options": options.to_dict(), "estimate": est.summary(),
            "tone_fit": {"iterations": joint.iterations, "history": joint.history},
            "studio": __version__,
            "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")}
    table = PatchTable(data.chart, data.name, data.code, observed, predicted, heldout, de, de_h, flag,
                       data.radiance, data.neutral)
    table.flag = ["outlier" if o else f for o, f in zip(options.thresholds.outliers(table, colourimetric), table.flag)]
    samples = {"code": data.code[used].tolist(), "linear": joint.targets.tolist()}
    return CameraCalibration(camera, WAVELENGTHS, est.curves, est.uncertainty, est.alpha, est.method,
                             joint.tone.to_dict(), samples, table, data.detections, stats, baselines,
                             prov, Review(), list(excluded))


def patch_data(cal: CameraCalibration) -> PatchData:
    """The measurement a stored calibration was fitted to (its flags before exclusion/outliers)."""
    p = cal.patches
    flag = ["ok" if f in ("excluded", "outlier") else f for f in p.flag]
    return PatchData(p.chart, p.name, p.code, p.radiance, flag, p.neutral, cal.detections)


def resolve(cal: CameraCalibration, excluded: list[str]) -> CameraCalibration:
    """Re-fit ``cal`` with ``excluded`` patches left out, from its stored codes and radiance.

    The review decision is reset to pending (the calibration changed); provenance keeps the
    original inputs and records the exclusions.
    """
    prov = cal.provenance
    opts = prov.get("options", {})
    options = CalibrationOptions(tuple(opts.get("charts", CalibrationOptions.charts)), opts.get("frames"),
                                 opts.get("method", "prior"), int(opts.get("folds", 10)),
                                 Thresholds.from_dict(opts.get("thresholds", {})))
    inputs = {k: v for k, v in prov.items() if k in ("inputs", "session")}
    return solve(cal.camera, patch_data(cal), np.asarray(prov["light"]), filter_name=prov.get("filter"),
                 options=options, excluded=list(excluded), provenance={**inputs, "resolved_from": prov.get("created")})


def calibrate_camera(ctx, session: Session, camera: str, radiance: dict, light: np.ndarray,
                     options: CalibrationOptions) -> tuple[CameraCalibration, dict[str, str]]:
    """Measure and fit one camera (not stored); returns it and per-chart problems."""
    cam = session.manifest.rig.camera(camera)
    manual = store.manual_corners(session).get(camera, {})
    ctx = as_progress(ctx)
    data, problems = measure_patches(ctx.subrange(0.0, 0.85), session, camera,
                                     radiance, options, manual)
    previous = None
    try:
        previous = store.load_calibration(session, camera)
    except (FileNotFoundError, store.CalibrationStoreError):
        pass
    excluded = [k for k in (previous.excluded if previous else [])
                if k in {f"{c}/{n}" for c, n in zip(data.chart, data.name)}]
    inputs = {"session": str(session.root), "camera": camera, "charts": sorted(data.detections),
              "chart_problems": problems, "manual_corners": sorted(manual)}
    cal = solve(camera, data, light, filter_name=cam.filter, options=options, excluded=excluded,
                provenance={"inputs": inputs})
    ctx.progress(1.0, f"{camera}: fitted")
    return cal, problems


def calibrate_session(ctx, session: Session | str | Path, cameras: list[str] | None = None,
                      options: CalibrationOptions | None = None, *, save: bool = True) -> SessionCalibration:
    """Engine step: calibrate ``cameras`` (default all) of a session and store each calibration.

    A camera that fails is reported in ``errors`` (its stored calibration, if any, is kept);
    the others go on. Input errors common to all cameras (no multispectral capture) raise.
    Cameras are measured and fitted :data:`WORKERS` at a time.
    """
    t0 = time.perf_counter()
    ctx = as_progress(ctx)
    session = session if isinstance(session, Session) else Session.open(session)
    options = options or CalibrationOptions()
    filmed = {c.chart for c in session.manifest.calibration.charts}
    charts = tuple(c for c in options.charts if c in filmed)
    if not charts:
        raise CalibrationInputError(f"the session has no footage of the charts {', '.join(options.charts)} "
                                    f"(it has: {', '.join(sorted(filmed)) or 'none'}); film a chart with every camera")
    options = replace(options, charts=charts)
    ids = [c.id for c in session.manifest.rig.cameras]
    cameras = list(cameras or ids)
    unknown = [c for c in cameras if c not in ids]
    if unknown:
        raise CalibrationInputError(f"unknown cameras {unknown}; the rig has {', '.join(ids)}")
    _import_before_threads()
    ctx.progress(0.0, "multispectral capture")
    radiance, light = measure_radiance(ctx.subrange(0.0, 0.1), session, charts)
    done, errors = {}, {}
    quiet = CancelOnly(ctx)
    # saving stays on this thread, in camera order as they finish (the session writer would
    # serialise concurrent saves anyway)
    with ThreadPoolExecutor(max_workers=max(1, min(WORKERS, len(cameras)))) as pool:
        futures = {pool.submit(calibrate_camera, quiet, session, cam, radiance, light, options): cam
                   for cam in cameras}
        for k, future in enumerate(as_completed(futures)):
            cam = futures[future]
            try:
                cal, _ = future.result()
            except Cancelled:
                raise
            except CalibrationInputError as exc:
                errors[cam] = str(exc)
            except VideoError as exc:   # a video the measurement did not expect to fail
                errors[cam] = f"camera {cam}: {exc}"
            except Exception as exc:  # noqa: BLE001 — one camera's fault must not lose the others' results
                errors[cam] = (f"camera {cam}: calibration failed unexpectedly ({type(exc).__name__}: {exc}); "
                               "the other cameras were calibrated and saved — please report this")
            else:
                if save:
                    store.save_calibration(session, cal)
                done[cam] = cal
            ctx.progress(0.1 + 0.9 * (k + 1) / len(cameras), f"{cam}: {'failed' if cam in errors else 'calibrated'}")
    order = {c: i for i, c in enumerate(cameras)}
    return SessionCalibration(dict(sorted(done.items(), key=lambda kv: order[kv[0]])),
                              dict(sorted(errors.items(), key=lambda kv: order[kv[0]])), light,
                              time.perf_counter() - t0)


def _import_before_threads() -> None:
    """Import what the workers import lazily, once, on this thread: colour-science's package
    imports are not thread-safe (two threads importing it at once raised a circular-import error)."""
    import colour  # noqa: F401
    from colour.characterisation import matrix_colour_correction  # noqa: F401


def pair_model(session: Session | str | Path, pair: int, *, require_accepted: bool = True, **model_options):
    """The six-primary model of stereo pair ``pair`` from its cameras' calibrations.

    Clear camera = the pair's left camera, filtered = its right one (the rig convention); the
    light is the one the multispectral capture measured. ``require_accepted`` refuses
    calibrations the supervisor has not accepted.
    """
    from studio.core.primaries import SixPrimaryModel

    s = session if isinstance(session, Session) else Session.open(session, check_files=False)
    left, right = s.manifest.rig.pairs()[pair]
    cals = [store.load_calibration(s, c.id) for c in (left, right)]
    if require_accepted:
        pending = [f"{c.camera} ({c.review.status})" for c in cals if c.review.status != "accepted"]
        if pending:
            raise ValueError(f"pair {pair}: calibrations not accepted by a supervisor: {', '.join(pending)}; "
                             "review them in the calibration panel")
    light = np.asarray(cals[0].provenance["light"])
    return SixPrimaryModel(np.clip(cals[0].curves, 0, None), np.clip(cals[1].curves, 0, None), light,
                           name=f"{s.manifest.name} pair {pair} ({left.id} + {right.id}, calibrated)",
                           **model_options)
