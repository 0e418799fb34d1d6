"""The geometry & sync review's engine steps: plain ``fn(ctx, ...)`` functions, no Qt.

They run on the engine's worker threads: reading the stored geometry and sync, detecting the
board corners again in the synchronised board footage (the stored geometry keeps figures, not
corners), every diagnostic of :mod:`studio.calibration.geometric.diagnostics`, the frames shown,
the re-solve after the supervisor excludes views, and the review file's writes. The state they
act on is :class:`studio.app.geo_review.GeoReviewModel`'s; the CLI can call them directly.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from studio.app.geo_review_plots import ResidualPlot, SyncTimeline, display_image, residual_plot, sync_timelines

__all__ = ["GeoReview", "BoardFrame", "FlashView", "load_geometry_review", "resolve_geometry", "save_decision",
           "save_geo_thresholds", "assembled_frame", "RIG_BOARD_HINT"]

#: the board recording seen by every camera (the rig-wide sweep, held where the face sits)
RIG_BOARD_HINT = "rig"


@dataclass
class BoardFrame:
    """The frame a camera's residual field is drawn on: ``rgb`` (H, W, 3) uint8 display picture
    of view ``view``'s assembled frame, its corners ``points`` (N, 2) px and residuals (N, 2) px."""

    camera: str
    view: str
    rgb: np.ndarray
    points: np.ndarray
    residuals: np.ndarray


@dataclass
class FlashView:
    """An assembled (virtual global-shutter) frame: ``rgb`` (H, W, 3) uint8, ``split_row`` where
    the flash splits between the two file frames (None: it lit one whole), ``weight`` and
    ``purity`` (H,) per row, ``frames`` the file frames summed."""

    recording: str
    flash: int
    camera: str
    rgb: np.ndarray
    split_row: float | None
    weight: np.ndarray
    purity: np.ndarray
    frames: list[int]


@dataclass
class GeoReview:
    """Everything the review shows, read and computed in the engine (see the module docstring).

    ``geometries`` camera → CameraGeometry; ``errors`` camera → why it has none or could not be
    read; ``diagnostics`` camera → CameraDiagnostics; ``residual_plots`` camera → ResidualPlot;
    ``pairs`` name → PairDiagnostics; ``sync`` recording → camera → SyncTimeline; ``frames``
    camera → BoardFrame; ``rig`` the 3-D drawing (``frustums`` camera → (5, 3) mm, ``filtered``
    camera → bool, ``boards`` (B, 4, 3) board outlines in the rig, ``face`` (3,) where the face
    sits: the rig-wide sweep's centre); ``state`` the review file; ``views`` the corners
    (:class:`~studio.calibration.geometric.pipeline.SessionViews`, reused by a re-solve)."""

    root: Path
    session: object
    geometries: dict
    errors: dict[str, str]
    diagnostics: dict
    residual_plots: dict[str, ResidualPlot]
    pairs: dict
    sync: dict[str, dict[str, SyncTimeline]]
    frames: dict[str, BoardFrame]
    rig: dict
    thresholds: object
    state: dict
    views: object = None
    notes: list[str] = field(default_factory=list)


def _rig_drawing(session, geometries, views, pairs_depth: float = 250.0) -> dict:
    from types import SimpleNamespace

    from studio.calibration.geometric.extrinsics import _pose
    from studio.reconstruct.display import frustum_points

    frustums, filtered = {}, {}
    for cam in session.manifest.rig.cameras:
        g = geometries.get(cam.id)
        if g is None:
            continue
        frustums[cam.id] = frustum_points(SimpleNamespace(width=g.size[0], height=g.size[1], K=g.K, R=g.R, t=g.t,
                                                          centre=g.centre), pairs_depth)
        filtered[cam.id] = bool(cam.filter)
    boards, rig_boards = [], []
    if views is not None:
        seen = set()
        for cam, per in views.detections.items():
            g = geometries.get(cam)
            if g is None:
                continue
            for v, d in sorted(per.items()):
                if v in seen or d.n < 6 or v not in g.views_used:
                    continue
                pose = _pose(d, g.K, g.dist)
                if pose is None:
                    continue
                seen.add(v)
                Rb, tb = pose
                o = d.object_points
                lo, hi = o.min(axis=0), o.max(axis=0)
                outline = np.array([[lo[0], lo[1], 0], [hi[0], lo[1], 0], [hi[0], hi[1], 0], [lo[0], hi[1], 0]])
                pc = outline @ Rb.T + tb                       # board → camera
                pr = (pc - g.t) @ g.R                           # camera → rig
                boards.append(pr)
                if RIG_BOARD_HINT in v.split(":")[0]:
                    rig_boards.append(pr.mean(axis=0))
    face = np.mean(rig_boards, axis=0) if rig_boards else (np.mean([b.mean(axis=0) for b in boards], axis=0)
                                                           if boards else np.full(3, np.nan))
    return {"frustums": frustums, "filtered": filtered, "boards": np.asarray(boards).reshape(-1, 4, 3),
            "face": face}


def _board_frame(reader, cam: str, diag, det_by_view) -> BoardFrame | None:
    """The used view with most corners, its assembled frame and residuals."""
    if reader is None or not diag.views:
        return None
    counts = np.bincount(diag.point_view, minlength=len(diag.views))
    i = int(np.argmax(counts))
    view = diag.views[i]
    rec, _, flash = view.rpartition(":")
    frame = reader.image(rec, int(flash), cam)
    sel = diag.point_view == i
    return BoardFrame(cam, view, display_image(frame.linear), diag.points[sel], diag.residuals[sel])


def _diagnose(ctx, out: GeoReview, cameras=None) -> None:
    """(Re)compute the diagnostics of ``cameras`` (default all) and every pair."""
    from studio.calibration.geometric.diagnostics import camera_diagnostics, pair_diagnostics
    dets = out.views.detections if out.views is not None else {}
    excluded = out.state.get("excluded", {})   # the review file as read (a damaged one: none)
    cams = [c for c in (cameras or list(out.geometries)) if c in out.geometries]
    for k, cam in enumerate(cams):
        ctx.progress(0.6 + 0.25 * k / max(len(cams), 1), f"{cam}: residuals, coverage, cross-validation")
        d = camera_diagnostics(out.geometries[cam], dets.get(cam, {}), excluded.get(cam, []))
        out.diagnostics[cam] = d
        out.residual_plots[cam] = residual_plot(d.residuals)
    out.pairs.clear()
    for left, right in out.session.manifest.rig.pairs().values():
        if left.id in out.geometries and right.id in out.geometries:
            p = pair_diagnostics(out.geometries[left.id], out.geometries[right.id], dets)
            out.pairs[p.name] = p
    out.rig = _rig_drawing(out.session, out.geometries, out.views)


def _frames(ctx, out: GeoReview, cameras=None) -> None:
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")   # the reader's tone-curve warnings: the sync and calibration reported them
        _read_frames(ctx, out, cameras)


def _read_frames(ctx, out: GeoReview, cameras=None) -> None:
    from studio.sync.errors import SyncError
    from studio.sync.reader import FlashReader

    try:
        reader = FlashReader(out.session)
    except (SyncError, FileNotFoundError) as exc:
        out.notes.append(f"no assembled frames: {exc}")
        return
    try:
        for cam in cameras or list(out.diagnostics):
            ctx.progress(0.9, f"{cam}: the board frame")
            try:
                f = _board_frame(reader, cam, out.diagnostics[cam], None)
            except (SyncError, ValueError) as exc:
                out.notes.append(f"{cam}: no board frame ({exc})")
                continue
            if f is not None:
                out.frames[cam] = f
    finally:
        reader.close()


def load_geometry_review(ctx, path: str | Path) -> GeoReview:
    """Open a session and compute everything the review shows (module docstring). A camera
    without geometry, a damaged file, a session without sync: each is a note or a camera's error;
    what is there is still shown."""
    import warnings

    from studio.calibration.errors import CalibrationInputError
    from studio.calibration.geometric import review_store
    from studio.calibration.geometric.pipeline import detect_session
    from studio.calibration.geometric.review import GeometryThresholds
    from studio.calibration.geometric.store import GeometryStoreError, geometry_path, load_camera_geometry
    from studio.engine.progress import as_progress
    from studio.session import Session
    from studio.sync.store import load_sync

    ctx = as_progress(ctx)
    ctx.progress(0.02, "opening the session")
    session = Session.open(path, check_files=False)
    geometries, errors, notes = {}, {}, []
    for cam in session.manifest.rig.cameras:
        if not session.path(geometry_path(cam.id)).exists():
            errors[cam.id] = f"{cam.id} has no geometric calibration; run: studio calibrate geometric {session.root}"
            continue
        try:
            geometries[cam.id] = load_camera_geometry(session, cam.id)
        except GeometryStoreError as exc:
            errors[cam.id] = str(exc)
    try:
        state = review_store.load_state(session)
        thresholds = review_store.load_thresholds(session)
    except review_store.ReviewStoreError as exc:
        notes.append(f"{exc} (using the default thresholds)")
        state, thresholds = {"thresholds": {}, "decisions": {}, "excluded": {}}, GeometryThresholds()
    out = GeoReview(session.root, session, geometries, errors, {}, {}, {}, {}, {}, {}, thresholds, state, None, notes)
    ctx.progress(0.05, "reading the strobe sync")
    try:
        synced = load_sync(session)
    except (FileNotFoundError, ValueError) as exc:
        notes.append(f"no strobe synchronisation: {exc}")
        synced = None
    if synced is not None:
        for rec in synced:
            out.sync[rec] = sync_timelines(synced[rec], session.manifest.rig.frame_rate)
    if geometries and synced is not None:
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")   # the calibration already reported the reader's warnings
                out.views = detect_session(ctx.subrange(0.08, 0.6), session)
        except CalibrationInputError as exc:
            notes.append(f"board corners not available: {exc}")
    _diagnose(ctx, out)
    _frames(ctx, out)
    ctx.progress(1.0, f"{len(geometries)} camera(s), {len(out.pairs)} pair(s), {len(out.sync)} recording(s)")
    return out


def resolve_geometry(ctx, review: GeoReview, exclusions: dict[str, list[str]]) -> GeoReview:
    """Store the exclusions, re-solve the rig without those views (every camera: the solve is
    joint) from the corners already detected, save it, and recompute the diagnostics. Earlier
    decisions then read back as pending (they were made on another fit)."""
    from studio.calibration.errors import CalibrationInputError
    from studio.calibration.geometric import review_store
    from studio.calibration.geometric.pipeline import calibrate_session
    from studio.engine.progress import as_progress

    ctx = as_progress(ctx)
    if review.views is None:
        raise CalibrationInputError(f"{review.root}: the board corners were not detected (see the review's notes); "
                                    "sync the board recordings and calibrate first")
    n = sum(len(v) for v in exclusions.values())
    ctx.progress(0.05, f"re-solving the rig without {n} view(s)")
    run = calibrate_session(ctx.subrange(0.05, 0.55), review.session, views=review.views, exclude=exclusions,
                            save=False)
    lost = [c for c in review.geometries if c not in run.geometries]
    if lost:   # nothing saved: every camera's previous calibration stays
        raise CalibrationInputError("the re-solve left " + ", ".join(lost) + " without geometry ("
                                    + "; ".join(run.errors.get(c, "") for c in lost)
                                    + "): bring views back and re-solve; nothing was saved")
    ctx.progress(0.56, "saving")   # a cancel before this point leaves every file as it was
    from studio.calibration.geometric.store import save_camera_geometry

    review_store.save_exclusions(review.session, exclusions)
    for cam, g in run.geometries.items():
        save_camera_geometry(review.session, g, params={"camera": cam, "model": g.provenance["distortion_model"],
                                                        "excluded": len(exclusions.get(cam, []))})
    review.geometries.update(run.geometries)
    review.state = review_store.load_state(review.session)
    _diagnose(ctx, review)
    _frames(ctx, review)
    return review


def save_decision(ctx, root: Path, subject: str, status: str, reviewer: str, note: str, fit: str) -> dict:
    from studio.calibration.geometric import review_store

    from studio.engine.progress import as_progress

    as_progress(ctx).progress(0.5, f"recording the review of {subject}")
    review_store.set_decision(root, subject, status, reviewer, note, fit)
    return review_store.load_state(root)


def save_geo_thresholds(ctx, root: Path, thresholds):
    from studio.calibration.geometric import review_store

    from studio.engine.progress import as_progress

    as_progress(ctx).progress(0.5, "saving thresholds")
    return review_store.save_thresholds(root, thresholds)


def assembled_frame(ctx, root: Path, recording: str, flash: int, camera: str) -> FlashView:
    """One camera's virtual global-shutter frame of a flash, for the split-row view."""
    import warnings

    from studio.sync.reader import FlashReader

    from studio.engine.progress import as_progress

    as_progress(ctx).progress(0.2, f"{recording}: assembling flash {flash} of {camera}")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with FlashReader(root) as reader:
            f = reader.image(recording, flash, camera)
    return FlashView(recording, flash, camera, display_image(f.linear), f.split_row, f.weight, f.purity, f.frames)
