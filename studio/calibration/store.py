"""Where radiometric calibrations live in a session, and how they are read and written.

Layout inside the session folder (all JSON, written atomically: temp file + fsync + rename, so a
killed process leaves the previous file intact; recorded as manifest artifacts):

    calibration/radiometric/<camera>.json     one CameraCalibration per camera (artifact
                                              ``radiometric-<camera>``, kind ``radiometric-calibration``)
    calibration/radiometric/corners.json      manual chart corners the supervisor clicked:
                                              {camera: {chart: [[x, y] × 4]}} (image px; TL, TR, BR, BL)
    calibration/radiometric/thresholds.json   the supervisor's pass/warn thresholds

Saving one camera never touches another camera's file: re-calibrating cam3 cannot lose cam1.
Reading a damaged or foreign file raises :class:`CalibrationStoreError` naming the file.
"""

from __future__ import annotations

import datetime as _dt
import json
from pathlib import Path
from typing import Any

import numpy as np

from studio.calibration.result import CameraCalibration, Review, Thresholds
from studio.session.atomic import write_json_atomic
from studio.session.manifest import Artifact
from studio.session.session import Session

__all__ = ["CalibrationStoreError", "FOLDER", "calibration_path", "save_calibration",
           "load_calibration", "load_calibrations", "set_review", "manual_corners",
           "save_manual_corners", "load_thresholds", "save_thresholds"]

FOLDER = "calibration/radiometric"


class CalibrationStoreError(ValueError):
    """A stored calibration file is missing, unreadable or not what it should be."""


def _session(session: Session | str | Path) -> Session:
    return session if isinstance(session, Session) else Session.open(session, check_files=False)


def calibration_path(camera: str) -> str:
    """Session-relative path of a camera's calibration file."""
    return f"{FOLDER}/{camera}.json"


def _read_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise CalibrationStoreError(f"{path}: unreadable ({e}); re-run the calibration of this "
                                    "camera or restore the file") from None


def save_calibration(session: Session | str | Path, cal: CameraCalibration) -> Path:
    """Write ``cal`` to its file and record the artifact in the manifest; returns the file."""
    s = _session(session)
    rel = calibration_path(cal.camera)
    path = write_json_atomic(s.path(rel), cal.to_dict())
    s.add_artifact(Artifact(f"radiometric-{cal.camera}", "radiometric-calibration", rel,
                            step="calibrate radiometric",
                            params={"method": cal.method, "alpha": float(cal.alpha),
                                    "review": cal.review.status}))
    return path


def load_calibration(session: Session | str | Path, camera: str) -> CameraCalibration:
    """The stored calibration of ``camera``; ``FileNotFoundError`` if it has none."""
    s = _session(session)
    path = s.path(calibration_path(camera))
    if not path.exists():
        raise FileNotFoundError(f"camera {camera} has no radiometric calibration yet ({path}); "
                                f"run: studio calibrate radiometric {s.root} --camera {camera}")
    data = _read_json(path)          # raises CalibrationStoreError naming the file
    try:
        cal = CameraCalibration.from_dict(data)
    except (ValueError, TypeError) as e:
        raise CalibrationStoreError(f"{path}: {e}") from None
    if cal.camera != camera:
        raise CalibrationStoreError(f"{path} holds camera {cal.camera!r}, expected {camera!r}")
    return cal


def load_calibrations(session: Session | str | Path) -> dict[str, CameraCalibration]:
    """Every stored calibration of the session's cameras, in rig order (cameras without one are
    left out; a damaged file raises)."""
    s = _session(session)
    out = {}
    for cam in s.manifest.rig.cameras:
        if s.path(calibration_path(cam.id)).exists():
            out[cam.id] = load_calibration(s, cam.id)
    return out


def set_review(session: Session | str | Path, camera: str, status: str, reviewer: str = "",
               note: str = "") -> CameraCalibration:
    """Record the supervisor's accept/reject of a camera's calibration (with time, UTC)."""
    s = _session(session)
    cal = load_calibration(s, camera)
    cal.review = Review(status, reviewer, _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
                        note)
    save_calibration(s, cal)
    return cal


def manual_corners(session: Session | str | Path) -> dict[str, dict[str, np.ndarray]]:
    """camera → chart → (4, 2) corners the supervisor clicked (empty if none)."""
    s = _session(session)
    path = s.path(f"{FOLDER}/corners.json")
    if not path.exists():
        return {}
    data = _read_json(path)
    try:
        return {cam: {chart: _corners(c) for chart, c in charts.items()} for cam, charts in data.items()}
    except (AttributeError, ValueError) as e:
        raise CalibrationStoreError(f"{path}: {e}") from None


def _corners(c) -> np.ndarray:
    a = np.asarray(c, dtype=float)
    if a.shape != (4, 2) or not np.all(np.isfinite(a)):
        raise ValueError(f"corners must be 4 finite (x, y) points, got shape {a.shape}")
    return a


def save_manual_corners(session: Session | str | Path, camera: str, chart: str, corners) -> Path:
    """Store (or, with ``corners=None``, forget) manual corners for a camera's chart."""
    s = _session(session)
    data = {cam: {ch: c.tolist() for ch, c in charts.items()} for cam, charts in manual_corners(s).items()}
    if corners is None:
        data.get(camera, {}).pop(chart, None)
    else:
        data.setdefault(camera, {})[chart] = _corners(corners).tolist()
    return write_json_atomic(s.path(f"{FOLDER}/corners.json"), {k: v for k, v in data.items() if v})


def load_thresholds(session: Session | str | Path) -> Thresholds:
    """The session's thresholds (defaults when none were saved)."""
    s = _session(session)
    path = s.path(f"{FOLDER}/thresholds.json")
    if not path.exists():
        return Thresholds()
    try:
        return Thresholds.from_dict(_read_json(path))
    except (TypeError, ValueError) as e:
        raise CalibrationStoreError(f"{path}: {e}") from None


def save_thresholds(session: Session | str | Path, thresholds: Thresholds) -> Path:
    s = _session(session)
    return write_json_atomic(s.path(f"{FOLDER}/thresholds.json"), thresholds.to_dict())
