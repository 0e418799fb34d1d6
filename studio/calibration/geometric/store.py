"""Where the geometric calibration lives in a session, and how every later stage reads it.

Layout inside the session folder (JSON written atomically: temp file + fsync + rename; recorded as
manifest artifacts ``geometric-<camera>``, kind ``geometric-calibration``, like the radiometric
ones):

    calibration/geometric/<camera>.json     one CameraGeometry per camera

Conventions (the contract the reconstruction relies on):

- rig frame: millimetres; ``x_camera = R · X_rig + t``; which camera or board pose defines the rig
  frame is stated in ``provenance["rig_frame"]`` by the calibration that wrote the file;
- OpenCV camera axes (x right, y down, z forward), pixel centres at integer coordinates;
- ``K`` (3, 3) px, ``dist`` (n,) in OpenCV's order (k1, k2, p1, p2[, k3, ...]) — n is the
  distortion model the calibration chose (``provenance["distortion_model"]`` names it);
- ``size`` (width, height) px of the images the intrinsics hold for.

Saving one camera never touches another's file. A damaged or foreign file raises
:class:`GeometryStoreError` naming the file.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from studio.session.atomic import write_json_atomic
from studio.session.manifest import Artifact
from studio.session.session import Session

__all__ = ["FOLDER", "KIND", "CameraGeometry", "GeometryStoreError", "geometry_path",
           "save_camera_geometry", "load_camera_geometry", "load_rig_geometry"]

FOLDER = "calibration/geometric"
KIND = "geometric-calibration"


class GeometryStoreError(ValueError):
    """A stored geometric calibration is unreadable or not what it should be."""


@dataclass
class CameraGeometry:
    """One camera's calibrated geometry.

    ``K`` (3, 3) px; ``dist`` (n,) OpenCV order; ``R`` (3, 3) and ``t`` (3,) mm, rig → camera;
    ``size`` (width, height) px; ``rms_px`` the reprojection RMS (px) of the views used;
    ``sigma`` 1σ parameter uncertainties by name (e.g. ``fx``, ``cx``, ``k1``: px or unitless;
    ``rx`` rad, ``tx`` mm); ``views_used`` / ``views_rejected`` (name → reason) the board views;
    ``residuals`` summary figures (px); ``provenance`` where it came from (recordings, OpenCV
    version, distortion model, rig frame definition, time).
    """

    camera: str
    K: np.ndarray
    dist: np.ndarray
    R: np.ndarray
    t: np.ndarray
    size: tuple[int, int]
    rms_px: float = math.nan
    sigma: dict[str, float] = field(default_factory=dict)
    views_used: list[str] = field(default_factory=list)
    views_rejected: dict[str, str] = field(default_factory=dict)
    residuals: dict[str, float] = field(default_factory=dict)
    provenance: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.K = np.asarray(self.K, dtype=np.float64).reshape(3, 3)
        self.dist = np.asarray(self.dist, dtype=np.float64).ravel()
        self.R = np.asarray(self.R, dtype=np.float64).reshape(3, 3)
        self.t = np.asarray(self.t, dtype=np.float64).reshape(3)
        self.size = (int(self.size[0]), int(self.size[1]))
        for name, a in (("K", self.K), ("dist", self.dist), ("R", self.R), ("t", self.t)):
            if not np.all(np.isfinite(a)):
                raise ValueError(f"camera {self.camera}: {name} is not finite")
        if abs(np.linalg.det(self.R) - 1.0) > 1e-6:
            raise ValueError(f"camera {self.camera}: R is not a rotation (det {np.linalg.det(self.R):.6f})")
        if self.size[0] <= 0 or self.size[1] <= 0:
            raise ValueError(f"camera {self.camera}: image size {self.size} is not positive")

    @property
    def centre(self) -> np.ndarray:
        """Camera centre (3,) in rig mm."""
        return -self.R.T @ self.t

    def to_dict(self) -> dict:
        """JSON-ready dict (lists and floats only)."""
        return {"camera": self.camera, "convention": "x_camera = R @ X_rig + t (mm); OpenCV axes",
                "K": self.K.tolist(), "dist": self.dist.tolist(), "R": self.R.tolist(),
                "t": self.t.tolist(), "size": list(self.size), "rms_px": _num(self.rms_px),
                "sigma": {k: _num(v) for k, v in self.sigma.items()},
                "views_used": list(self.views_used), "views_rejected": dict(self.views_rejected),
                "residuals": {k: _num(v) for k, v in self.residuals.items()},
                "provenance": self.provenance}

    @classmethod
    def from_dict(cls, d: dict) -> "CameraGeometry":
        """Inverse of :meth:`to_dict`; ``ValueError``/``KeyError`` on a malformed dict."""
        return cls(camera=str(d["camera"]), K=d["K"], dist=d["dist"], R=d["R"], t=d["t"],
                   size=tuple(d["size"]), rms_px=_float(d.get("rms_px")),
                   sigma={k: _float(v) for k, v in d.get("sigma", {}).items()},
                   views_used=list(d.get("views_used", [])),
                   views_rejected=dict(d.get("views_rejected", {})),
                   residuals={k: _float(v) for k, v in d.get("residuals", {}).items()},
                   provenance=dict(d.get("provenance", {})))


def _num(v: float) -> float | None:
    """JSON has no NaN: a missing figure is null."""
    v = float(v)
    return v if math.isfinite(v) else None


def _float(v) -> float:
    return math.nan if v is None else float(v)


def _session(session: Session | str | Path) -> Session:
    return session if isinstance(session, Session) else Session.open(session, check_files=False)


def geometry_path(camera: str) -> str:
    """Session-relative path of a camera's geometric calibration file."""
    return f"{FOLDER}/{camera}.json"


def save_camera_geometry(session: Session | str | Path, geo: CameraGeometry, *,
                         params: dict | None = None) -> Path:
    """Write ``geo`` to its file and record the artifact in the manifest; returns the file."""
    s = _session(session)
    rel = geometry_path(geo.camera)
    path = write_json_atomic(s.path(rel), geo.to_dict())
    s.add_artifact(Artifact(f"geometric-{geo.camera}", KIND, rel, step="calibrate geometric",
                            params={"rms_px": _num(geo.rms_px), **(params or {})}))
    return path


def load_camera_geometry(session: Session | str | Path, camera: str) -> CameraGeometry:
    """The stored geometry of ``camera``; ``FileNotFoundError`` (saying what to run) if none."""
    s = _session(session)
    path = s.path(geometry_path(camera))
    if not path.exists():
        raise FileNotFoundError(f"camera {camera} has no geometric calibration yet ({path}); "
                                f"run: studio calibrate geometric {s.root}")
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        geo = CameraGeometry.from_dict(data)
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, KeyError, TypeError, ValueError) as e:
        raise GeometryStoreError(f"{path}: unreadable ({e}); re-run the geometric calibration "
                                 "or restore the file") from None
    if geo.camera != camera:
        raise GeometryStoreError(f"{path} holds camera {geo.camera!r}, expected {camera!r}")
    return geo


def load_rig_geometry(session: Session | str | Path, *, require_all: bool = True) -> dict[str, CameraGeometry]:
    """Every camera's geometry in rig order. With ``require_all`` a camera without one raises
    ``FileNotFoundError`` naming the cameras; otherwise those are left out."""
    s = _session(session)
    ids = [c.id for c in s.manifest.rig.cameras]
    missing = [c for c in ids if not s.path(geometry_path(c)).exists()]
    if missing and require_all:
        raise FileNotFoundError(f"no geometric calibration for {', '.join(missing)} in {s.root}; "
                                f"run: studio calibrate geometric {s.root}")
    return {c: load_camera_geometry(s, c) for c in ids if c not in missing}
