"""The calibration review's engine steps: plain ``fn(ctx, ...)`` functions, no Qt.

They run on the engine's worker threads (see :mod:`studio.engine.jobs`), so the review panel never
reads a video, re-fits a response or writes a file on the GUI thread; the CLI can call them
directly. The state they act on is :class:`studio.app.review.ReviewModel`'s.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from studio.app.review_plots import CameraPlots, camera_plots
from studio.calibration import store
from studio.calibration.result import CameraCalibration, Review, Thresholds

Solver = Callable[[CameraCalibration, list[str]], CameraCalibration]


def default_solver(cal: CameraCalibration, excluded: list[str]) -> CameraCalibration:
    """The pipeline's re-solve (:func:`studio.calibration.pipeline.resolve`), imported when first
    used so that opening the panel does not load SciPy and colour-science."""
    from studio.calibration.pipeline import resolve

    return resolve(cal, excluded)


@dataclass
class LoadedSession:
    root: Path
    session: object                                  # studio.session.Session
    cals: dict[str, CameraCalibration]
    errors: dict[str, str]                           # camera → why its file could not be read
    thresholds: Thresholds
    thresholds_saved: bool = False
    threshold_error: str = ""
    corners: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)
    corner_error: str = ""
    plots: dict[str, CameraPlots] = field(default_factory=dict)   # camera → its plots' arrays


@dataclass
class ResolvedCamera:
    """A re-solve's stored calibration and its plots' arrays."""

    cal: CameraCalibration
    plots: CameraPlots


def load_session(ctx, path: str | Path) -> LoadedSession:
    """Open a session and read every camera's calibration; a damaged file is reported for its
    camera, and the others still load (the supervisor can review what is there)."""
    from studio.session import Session

    ctx.progress(0.05, "opening the session")
    session = Session.open(path, check_files=False)
    cams = session.manifest.rig.cameras
    cals, errors = {}, {}
    for k, cam in enumerate(cams):
        ctx.progress(0.1 + 0.8 * k / max(len(cams), 1), f"reading {cam.id}'s calibration")
        if not session.path(store.calibration_path(cam.id)).exists():
            continue
        try:
            cals[cam.id] = store.load_calibration(session, cam.id)
        except (ValueError, OSError) as exc:
            errors[cam.id] = str(exc)
    out = LoadedSession(session.root, session, cals, errors, Thresholds())
    try:
        out.thresholds = store.load_thresholds(session)
        out.thresholds_saved = session.path(f"{store.FOLDER}/thresholds.json").exists()
    except (ValueError, OSError) as exc:
        out.threshold_error = f"{exc} (using the default thresholds)"
    try:
        out.corners = store.manual_corners(session)
    except (ValueError, OSError) as exc:
        out.corner_error = str(exc)
    # the charts' reference layouts (colour-science data, ≈2 s to import) are read here, off the
    # GUI thread; the views then find them cached
    from studio.core.charts import CHART_NAMES, chart

    for name in {c.chart for c in session.manifest.calibration.charts} & set(CHART_NAMES):
        chart(name)
    ctx.progress(0.95, "preparing the plots")
    out.plots = {cam: camera_plots(cal) for cam, cal in cals.items()}   # here, not on the GUI thread
    return out


def resolve_camera(ctx, root: Path, cal: CameraCalibration, excluded: list[str], solver: Solver) -> ResolvedCamera:
    """Re-fit ``cal`` without ``excluded`` and store it. The previous decision no longer applies
    to the new fit, so the review goes back to pending (with a note of what it was)."""
    ctx.progress(0.05, f"re-solving {cal.camera} without {len(excluded)} patch{'es' * (len(excluded) != 1)}")
    new = solver(cal, sorted(excluded))
    ctx.progress(0.9, f"saving {cal.camera}")   # a cancel before this point leaves the file as it was
    new.excluded = sorted(excluded)
    old = cal.review
    note = (f"re-solved with {len(excluded)} excluded patches; previous decision: {old.status}"
            + (f" by {old.reviewer}" if old.reviewer else ""))
    new.review = Review("pending", "", "", note)
    store.save_calibration(root, new)
    ctx.progress(0.95, "preparing the plots")
    return ResolvedCamera(new, camera_plots(new))


def save_review(ctx, root: Path, camera: str, status: str, reviewer: str, note: str) -> CameraCalibration:
    ctx.progress(0.5, f"recording the review of {camera}")
    return store.set_review(root, camera, status, reviewer, note)


def save_corners(ctx, root: Path, camera: str, chart: str, corners) -> dict:
    ctx.progress(0.5, f"saving {camera}'s {chart} corners")
    store.save_manual_corners(root, camera, chart, corners)
    return store.manual_corners(root)


def save_thresholds(ctx, root: Path, thresholds: Thresholds) -> Thresholds:
    ctx.progress(0.5, "saving thresholds")
    store.save_thresholds(root, thresholds)
    return thresholds


def read_chart_frame(ctx, path: Path) -> np.ndarray:
    """The middle frame of a chart video as uint8 code values (what the camera recorded)."""
    from studio.session.video import VideoReader

    ctx.progress(0.2, f"reading {Path(path).name}")
    with VideoReader(path) as reader:
        return reader.read(len(reader) // 2)


def png_bytes(rgb: np.ndarray) -> bytes:
    """(H, W, 3) uint8 RGB → PNG file bytes (OpenCV; off the GUI thread)."""
    import cv2

    ok, data = cv2.imencode(".png", np.ascontiguousarray(np.asarray(rgb, np.uint8)[..., ::-1]))
    if not ok:
        raise ValueError("could not encode a plot as PNG")
    return data.tobytes()


def write_report(ctx, path: Path, text: str | Callable[[], str]) -> Path:
    """Write the report's HTML atomically (a half-written report never replaces a good one).
    ``text`` may be a function making it (its plots encoded here, in the engine)."""
    from studio.session.atomic import write_text_atomic

    if callable(text):
        ctx.progress(0.2, f"encoding {Path(path).name}'s plots")
        text = text()
    ctx.progress(0.8, f"writing {Path(path).name}")
    return write_text_atomic(path, text)
