"""Engine step ``calibrate geometric``: a session's board footage → every camera's CameraGeometry.

1. **Frames**: the board recordings are filmed under the strobe, so a camcorder frame holds two
   flashes' worth of a moving board; every view is read as the virtual global-shutter frame of
   one flash (:class:`studio.sync.reader.FlashReader`, linear), which needs the session's
   synchronisation (``studio sync SESSION``) — the flash is also what makes the views of several
   cameras one instant.
2. **Corners** per camera and flash (:mod:`.detect`), the board from each recording's own board
   description (a user's printed board of any size and dictionary).
3. **Intrinsics** per camera (:mod:`.intrinsics`): distortion model on held-out views, outlier
   views rejected with reasons.
4. **Extrinsics** of every camera in the reference camera's frame (:mod:`.extrinsics`), and per
   stereo pair its baseline, relative rotation and triangulated board error.
5. **Saved** per camera (:func:`studio.calibration.geometric.store.save_camera_geometry`) only
   when everything asked for is solved; a camera that fails (never saw the board, too few views,
   no view shared with the rest) is reported in ``errors`` with what to do, and its previous file,
   like every other camera's, is left as it was. Input errors of the whole session (no board
   recording, no synchronisation, a board other than declared) raise before anything is written.

``cameras`` limits what is *saved*: the rig solve always uses every camera's views (the rig frame
is the reference camera's, and the pairs are linked through the others).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from studio.calibration.errors import CalibrationInputError
from studio.calibration.geometric.detect import BoardDetection, board_from_spec, detect_corners, _detector
from studio.calibration.geometric.extrinsics import (ExtrinsicsResult, PairCheck, PairLinkError, calibrate_rig,
                                                     pair_check)
from studio.calibration.geometric.intrinsics import MODELS, IntrinsicsResult, TooFewViews, calibrate_detections
from studio.calibration.geometric.store import CameraGeometry, save_camera_geometry
from studio.engine.progress import as_progress
from studio.session import Session

__all__ = ["GeometricOptions", "GeometricRun", "detect_session", "calibrate_session"]


@dataclass(frozen=True)
class GeometricOptions:
    """``reference``: the camera defining the rig frame (default: the rig's first camera with
    intrinsics); ``models``: the distortion models tried (fewest terms first); ``folds``: held-out
    blocks of views for the model choice; ``joint_intrinsics``: the rig's bundle adjustment refines
    every camera's intrinsics too (else they stay the per-camera fit's)."""

    reference: str | None = None
    models: tuple[str, ...] = tuple(MODELS)
    folds: int = 4
    joint_intrinsics: bool = True

    def to_dict(self) -> dict[str, Any]:
        return {"reference": self.reference, "models": list(self.models), "folds": self.folds,
                "joint_intrinsics": self.joint_intrinsics}


@dataclass
class SessionViews:
    """Corners found in a session's board footage: camera → view ("recording:flash") → detection;
    ``sizes`` camera → (w, h) px; ``recordings`` camera → the board recordings it filmed;
    ``notes`` what could not be read (camera → messages); ``warnings`` of the frame reader."""

    detections: dict[str, dict[str, BoardDetection]] = field(default_factory=dict)
    sizes: dict[str, tuple[int, int]] = field(default_factory=dict)
    recordings: dict[str, list[str]] = field(default_factory=dict)
    boards: dict[str, dict] = field(default_factory=dict)
    notes: dict[str, list[str]] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)


@dataclass
class GeometricRun:
    """What :func:`calibrate_session` did: geometries made (and saved), errors per camera, the
    per-camera intrinsics, the rig solve and the per-pair checks."""

    geometries: dict[str, CameraGeometry]
    errors: dict[str, str]
    intrinsics: dict[str, IntrinsicsResult]
    extrinsics: ExtrinsicsResult | None
    pairs: list[PairCheck]
    seconds: float = 0.0
    warnings: list[str] = field(default_factory=list)

    def summary_rows(self) -> list[dict[str, Any]]:
        """One row per camera (calibrated or failed) for tables and JSON (K, dist, R, t included)."""
        rows = []
        for cam, g in self.geometries.items():
            r = self.intrinsics[cam]
            rows.append({"camera": cam, "status": "calibrated", "views_used": len(g.views_used),
                         "views_rejected": len(g.views_rejected), "model": g.provenance.get("distortion_model"),
                         "rms_px": round(r.rms, 4), "heldout_px": round(r.heldout_px, 4),
                         "rig_rms_px": round(g.rms_px, 4),
                         "fx": round(float(g.K[0, 0]), 3), "fx_sigma": round(g.sigma.get("fx", np.nan), 3),
                         "K": g.K.tolist(), "dist": g.dist.tolist(), "R": g.R.tolist(), "t": g.t.tolist(),
                         "rejected": dict(g.views_rejected)})
        rows += [{"camera": cam, "status": "failed", "error": err} for cam, err in self.errors.items()]
        return rows

    def pair_rows(self) -> list[dict[str, Any]]:
        return [{"pair": f"{p.left}-{p.right}", "baseline_mm": round(p.baseline_mm, 4),
                 "rotation_deg": round(p.rotation_deg, 4), "triangulation_rms_mm": round(p.triangulation_rms_mm, 4),
                 "views": p.views} for p in self.pairs]


def _reader(session: Session, tones):
    from studio.sync.errors import SyncError
    from studio.sync.reader import FlashReader

    try:
        return FlashReader(session, tones=tones)
    except (SyncError, FileNotFoundError) as exc:
        raise CalibrationInputError(f"the board recordings of {session.root} are not synchronised ({exc}); "
                                    f"run: studio sync {session.root} — then calibrate again") from None


def detect_session(ctx, session: Session, *, tones=None, cache: bool = True) -> SessionViews:
    """Corners of every camera in every flash of every board recording (module docstring).
    ``cache``: reuse (and store) each recording and camera's detections cached in the session
    (:mod:`.detect_cache`: keyed by the video, the sync, the tone curve and the board)."""
    import warnings as _warnings

    from studio.calibration.geometric.detect_cache import BoardCache

    from studio.sync.errors import SyncError

    ctx = as_progress(ctx)
    boards = session.manifest.calibration.boards
    if not boards:
        raise CalibrationInputError(f"the session {session.root} has no board recording (calibration.boards): film "
                                    "the ChArUco board with every pair, and once held at the face for the whole rig")
    out = SessionViews()
    with _warnings.catch_warnings(record=True) as caught:
        _warnings.simplefilter("always")
        reader = _reader(session, tones)
        try:
            jobs = []
            for b in boards:
                rec = b.recording
                try:
                    board = board_from_spec(b.board)
                except ValueError as exc:
                    raise CalibrationInputError(f"recording {rec}: {exc}; correct calibration.boards[].board in "
                                                "session.json") from None
                out.boards[rec] = dict(b.board)
                synced = reader.cameras(rec) if rec in reader.recordings() else []
                for cam in b.videos:
                    out.recordings.setdefault(cam, []).append(rec)
                    if cam not in synced:
                        out.notes.setdefault(cam, []).append(
                            f"recording {rec} has no synchronised footage of camera {cam} (run studio sync; "
                            "see its warnings)")
                        continue
                    jobs.append((rec, cam, board, reader.flashes(rec), b.videos[cam].path))
            total = sum(len(j[3]) for j in jobs) or 1
            done = 0
            detectors = {}
            cached = BoardCache(session) if cache else None
            for rec, cam, board, flashes, video in jobs:
                key = cached.key(rec, cam, video, out.boards[rec], flashes, reader.tone(cam).lut) if cached else None
                hit = cached.load(rec, cam, key) if cached else None
                if hit is not None:
                    ctx.progress(done / total, f"{rec}: {cam} (cached)")
                    done += len(flashes)
                    dets, errors = hit
                else:
                    det = detectors.setdefault(rec, _detector(board))
                    dets, errors = [], []
                    for f in flashes:
                        ctx.progress(done / total, f"{rec}: {cam} flash {f}")
                        done += 1
                        try:
                            frame = reader.image(rec, f, cam)
                        except SyncError as exc:
                            errors.append(str(exc))
                            continue
                        dets.append(detect_corners(frame.linear, board, view=f"{rec}:{f}",
                                                   where=f"camera {cam}, recording {rec}", detector=det,
                                                   row_purity=frame.purity))
                    if cached:
                        cached.save(rec, cam, key, dets, errors)
                if errors:
                    out.notes.setdefault(cam, []).extend(errors)
                for d in dets:
                    out.detections.setdefault(cam, {})[d.view] = d
                    out.sizes[cam] = d.size
        finally:
            reader.close()
    out.warnings = sorted({str(w.message) for w in caught})
    return out


def _geometry(cam: str, r: IntrinsicsResult, ex: ExtrinsicsResult, views: SessionViews,
              pairs: list[PairCheck], options: GeometricOptions) -> CameraGeometry:
    sigma = dict(r.sigma)
    sigma.update(ex.sigma.get(cam, {}))
    residuals = {"rms_px": ex.rms.get(cam, np.nan), "single_camera_rms_px": r.rms, "heldout_px": r.heldout_px,
                 "rig_rms_px": ex.rms.get(cam, np.nan), **{f"heldout_{m}_px": v for m, v in r.heldout.items()}}
    for p in pairs:
        if cam in (p.left, p.right):
            residuals.update(pair_baseline_mm=p.baseline_mm, pair_rotation_deg=p.rotation_deg,
                             pair_triangulation_rms_mm=p.triangulation_rms_mm)
    recs = views.recordings.get(cam, [])
    prov = {"step": "calibrate geometric", "opencv": cv2.__version__, "distortion_model": r.model,
            "distortion_models_tried": list(r.heldout), "rig_frame": ex.rig_frame, "reference_camera": ex.reference,
            "units": "mm (the board's square_mm)", "recordings": recs,
            "boards": {rec: views.boards[rec] for rec in recs if rec in views.boards},
            "per_view_rms_px": {k: round(v, 4) for k, v in r.per_view.items()},
            "links": [list(link) for link in ex.links], "options": options.to_dict(),
            "method": "ChArUco detectBoard; calibrateCameraExtended with the model chosen on held-out views; "
                      "stereoCalibrate links + bundle adjustment of poses"
                      + (" and intrinsics" if ex.refined_intrinsics else "") + " (scipy least_squares, Huber 1 px)",
            "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
    n_dist = 5 if "k3" in MODELS[r.model][0] else 4
    return CameraGeometry(cam, ex.K[cam], ex.dist[cam][:n_dist], ex.R[cam], ex.t[cam], r.size,
                          rms_px=ex.rms.get(cam, np.nan), sigma=sigma,
                          views_used=r.views_used, views_rejected=dict(r.rejected), residuals=residuals,
                          provenance=prov)


def _without(views: SessionViews, exclude: dict[str, list[str]]) -> SessionViews:
    """A copy of ``views`` without the excluded views (the detections themselves are shared)."""
    from dataclasses import replace

    dets = {c: {v: d for v, d in per.items() if v not in set(exclude.get(c, []))}
            for c, per in views.detections.items()}
    return replace(views, detections=dets)


def calibrate_session(ctx, session: Session | str | Path, cameras: list[str] | None = None,
                      options: GeometricOptions | None = None, *, save: bool = True, tones=None,
                      views: SessionViews | None = None,
                      exclude: dict[str, list[str]] | None = None) -> GeometricRun:
    """Engine step: calibrate the geometry of ``cameras`` (default all) and store each (module
    docstring). ``tones`` overrides the frame reader's tone curves per camera (tests, benchmarks);
    ``views`` reuses corners already detected; ``exclude`` camera → views the supervisor left out
    (default: those stored by the review, :func:`.review_store.load_exclusions`) — they enter
    neither the camera's intrinsics nor the rig solve, and are listed as rejected."""
    t0 = time.perf_counter()
    ctx = as_progress(ctx)
    session = session if isinstance(session, Session) else Session.open(session)
    options = options or GeometricOptions()
    ids = [c.id for c in session.manifest.rig.cameras]
    wanted = list(cameras or ids)
    unknown = [c for c in wanted if c not in ids]
    if unknown:
        raise CalibrationInputError(f"unknown cameras {unknown}; the rig has {', '.join(ids)}")
    views = views or detect_session(ctx.subrange(0.0, 0.7), session, tones=tones)
    if exclude is None:
        from studio.calibration.geometric.review_store import load_exclusions

        exclude = load_exclusions(session)
    exclude = {c: sorted(set(v)) for c, v in exclude.items() if v}
    if exclude:
        views = _without(views, exclude)
    errors: dict[str, str] = {}
    intr: dict[str, IntrinsicsResult] = {}
    for k, cam in enumerate(ids):
        ctx.progress(0.7 + 0.2 * k / len(ids), f"{cam}: intrinsics")
        recs = ", ".join(views.recordings.get(cam, [])) or "no board recording"
        dets = list(views.detections.get(cam, {}).values())
        if not dets:
            why = "; ".join(views.notes.get(cam, [])) or f"camera {cam} filmed no board recording"
            errors[cam] = f"camera {cam} has no board frames ({recs}): {why}"
            continue
        try:
            intr[cam] = calibrate_detections(dets, views.sizes[cam], camera=cam, where=recs, models=options.models,
                                             folds=options.folds)
        except TooFewViews as exc:
            errors[cam] = str(exc)
    ctx.progress(0.9, "rig: bundle adjustment")
    ex, pairs = None, []
    linked = [c for c in ids if c in intr]
    if len(linked) >= 2:
        ref = options.reference if options.reference in intr else linked[0]
        try:
            ex = calibrate_rig({c: views.detections[c] for c in linked}, {c: (intr[c].K, intr[c].dist) for c in linked},
                               {c: views.sizes[c] for c in linked}, reference=ref, allow_partial=True,
                               free_terms={c: MODELS[intr[c].model][0] for c in linked} if options.joint_intrinsics
                               else None)
        except PairLinkError as exc:
            for c in linked:
                errors.setdefault(c, str(exc))
        else:
            errors.update({c: m for c, m in ex.unlinked.items()})
            intrinsics = {c: (ex.K[c], ex.dist[c]) for c in ex.R}
            for left, right in session.manifest.rig.pairs().values():
                if left.id in ex.R and right.id in ex.R:
                    pairs.append(pair_check(left.id, right.id, ex, views.detections, intrinsics))
    elif linked:
        errors.setdefault(linked[0], f"camera {linked[0]} is the only camera with intrinsics: the rig needs two or "
                                     "more calibrated cameras; see the other cameras' errors")
    geometries = {}
    for cam in wanted:
        if cam in errors or ex is None or cam not in ex.R:
            continue
        g = geometries[cam] = _geometry(cam, intr[cam], ex, views, pairs, options)
        for v in exclude.get(cam, []):
            g.views_rejected[v] = "excluded by the supervisor (review)"
        g.provenance["excluded_views"] = list(exclude.get(cam, []))
    if save:
        for cam, g in geometries.items():
            save_camera_geometry(session, g, params={"camera": cam, "model": g.provenance["distortion_model"],
                                                     "heldout_px": round(intr[cam].heldout_px, 4)})
    ctx.progress(1.0, f"{len(geometries)} camera(s) calibrated")
    return GeometricRun(geometries, {c: e for c, e in errors.items() if c in wanted}, intr, ex, pairs,
                        time.perf_counter() - t0, views.warnings)
