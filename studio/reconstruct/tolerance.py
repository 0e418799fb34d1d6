"""How far two pairs' surfaces may lie apart before one of them is wrong: the agreement threshold.

The cross-check (:mod:`studio.reconstruct.merge`) compares pair *i*'s points with pair *j*'s depth
along *j*'s lines of sight. Two healthy pairs still differ, for two reasons, and the threshold for
the ordered pair (i, j) adds them in quadrature (independent errors):

    threshold_ij = √( (m · e_ij)² + (n_σ · σ_cal,ij)² )   mm

* **Matching** — what the matcher leaves on a pair's surface, fixed in *pixels of disparity*, so
  in millimetres it scales with the pixel footprint at the face: a disparity error of δ px moves a
  pair's surface by ``δ · z² / (f · B)`` mm (z the face's depth in the pair's rectified frame, f
  its focal length in px, B the baseline in mm; z / f is the pixel footprint, z / B ≈ 7.3 on the
  virtual rig). ``e_ij`` is the root mean square of the two pairs' ``z² / (f B)``; ``m`` =
  :data:`MATCH_ALLOWANCE_PX`.
* **Calibration** — a pair's surface moves with its cameras' calibration errors. The stored
  geometric calibration gives each camera's 1σ pose uncertainties in the rig frame
  (:class:`studio.calibration.geometric.CameraGeometry.sigma`: ``rx ry rz`` rad, the rotation
  vector of rig → camera; ``tx ty tz`` mm) and each pair's board check (``residuals
  ["pair_triangulation_rms_mm"]``: the board's corners triangulated by the pair against the
  board's true shape). Only marginal σ are stored, not their correlations, and the two cameras of
  a pair are calibrated from the same board views: their pose errors are mostly common. So a
  pair's surface point is modelled (:func:`surface_covariance`) as moved by

  - the pair's *rigid* pose error: each pose parameter of either camera moved by ±σ and applied
    to the pair as a rigid body (the point then moves with the pair; first order, central
    differences: the linearised propagation of Hartley & Zisserman 2004, §5.2), the two cameras'
    covariances averaged (fully correlated within the pair), plus
  - the pair's own shape error, isotropic with the board check's RMS (per axis RMS / √3): what
    its relative pose and intrinsics leave on a triangulated point, measured where the board was.

  The intrinsics' marginal σ are not propagated on their own: on the tiny shoot's estimated
  calibration σ(cx) is 1.2–3.6 px, anticorrelated with the rotations that absorb it — taken as
  independent they gave thresholds of 75–150 mm (3σ) where the pairs agree to 2–3 mm.
  ``σ_cal,ij`` is the standard deviation of the difference of the two pairs' points along *j*'s
  line of sight; ``n_σ`` = :data:`CALIBRATION_SIGMAS`. Cameras without σ (the virtual rig's true
  cameras) contribute nothing.

The threshold is computed once per rig (it depends on the cameras only) and stated in the
reconstruction's summary next to the measured agreement.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from studio.reconstruct.cameras import Camera, StereoPair

__all__ = ["MATCH_ALLOWANCE_PX", "CALIBRATION_SIGMAS", "PAIR_RMS_KEY", "PairTolerance", "depth_per_disparity_px",
           "surface_covariance", "agreement_thresholds"]

#: Disparity discrepancy (px) two healthy pairs may show, as the cross-check's median |Δ|.
#: Measured (benchmarks/results/stereo.json, decoded H.264 frames, true cameras): healthy pairs'
#: median |Δ| is 0.30–0.49 px of disparity — demo preset 1.20–1.62 mm at 3.34 mm/px, hd 0.50–0.72
#: mm at 1.67 mm/px — and 0.05–0.09 px on noise-free frames. 0.75 px is 1.5× the largest healthy
#: figure (the fixed 2 mm it replaces was 0.6 px at the demo preset, where it was set; at the tiny
#: preset, 7.5 mm/px, it was 0.27 px: pairs of an estimated calibration fell out).
MATCH_ALLOWANCE_PX = 0.75

#: Calibration errors allowed, in standard deviations of the predicted offset (3σ: 0.27 % of
#: healthy rigs flagged if the errors were Gaussian and the σ right).
CALIBRATION_SIGMAS = 3.0

_ROT = ("rx", "ry", "rz")
_TRANS = ("tx", "ty", "tz")
#: Key of :attr:`Camera.sigma` holding the pair's board check (RMS mm), copied from the stored
#: calibration's ``residuals["pair_triangulation_rms_mm"]`` by the session source.
PAIR_RMS_KEY = "pair_triangulation_rms_mm"


@dataclass(frozen=True)
class PairTolerance:
    """The threshold of the ordered pair (i, j) and its parts (mm): ``matching`` = m·e_ij,
    ``calibration`` = n_σ·σ_cal,ij, ``threshold`` their quadrature sum."""

    i: int
    j: int
    matching: float
    calibration: float
    threshold: float

    def to_dict(self) -> dict:
        return {"i": self.i, "j": self.j, "matching_mm": round(self.matching, 3),
                "calibration_mm": round(self.calibration, 3), "threshold_mm": round(self.threshold, 3)}


def depth_per_disparity_px(rect, point: np.ndarray) -> float:
    """mm of depth one pixel of disparity is worth at rig ``point`` (3,) for a rectified pair
    (:class:`studio.reconstruct.rectify.Rectification`): ``z² / (f · B)``."""
    z = float(rect.from_rig(np.asarray(point, float)[None])[0, 2])
    return z * z / (rect.focal * rect.baseline)


def _perturbed_pose(cam: Camera, name: str, delta: float) -> tuple[np.ndarray, np.ndarray]:
    """(R, t) of ``cam`` with pose parameter ``name`` moved by ``delta`` (rad or mm)."""
    R, t = cam.R.astype(float), cam.t.astype(float).copy()
    if name in _ROT:
        rv = Rotation.from_matrix(R).as_rotvec()
        rv[_ROT.index(name)] += delta
        R = Rotation.from_rotvec(rv).as_matrix()
    else:
        t[_TRANS.index(name)] += delta
    return R, t


def _moved_with(cam: Camera, R: np.ndarray, t: np.ndarray, X: np.ndarray) -> np.ndarray:
    """Where rig point ``X`` appears when ``cam``'s true pose is (R, t) but its calibration says
    (cam.R, cam.t) — for the whole pair moved with it as a rigid body: the point the calibrated
    camera places at X's camera coordinates, ``cam.Rᵀ (R X + t − cam.t)``."""
    return cam.R.T @ (R @ X + t - cam.t)


def surface_covariance(pair: StereoPair, point: np.ndarray) -> np.ndarray:
    """(3, 3) mm² covariance of the point a pair triangulates at rig ``point`` (3,) mm from its
    calibration's σ: the rigid pose part (both cameras' pose σ, averaged) and the pair's board
    check, isotropic (module docstring). Zeros when neither camera has any σ."""
    X0 = np.asarray(point, float)
    cov = np.zeros((3, 3))
    cams = (pair.left, pair.right)
    for cam in cams:
        for name in _ROT + _TRANS:
            s = float(cam.sigma.get(name, 0.0) or 0.0)
            if not np.isfinite(s) or s <= 0:
                continue
            plus = _moved_with(cam, *_perturbed_pose(cam, name, s), X0)
            minus = _moved_with(cam, *_perturbed_pose(cam, name, -s), X0)
            dX = 0.5 * (plus - minus)
            cov += np.outer(dX, dX) / len(cams)
    rms = [float(c.sigma.get(PAIR_RMS_KEY, 0.0) or 0.0) for c in cams]
    rms = max((r for r in rms if np.isfinite(r)), default=0.0)
    return cov + np.eye(3) * rms * rms / 3.0


def agreement_thresholds(pairs: dict[int, StereoPair], rects: dict, centre: np.ndarray, *,
                         match_px: float = MATCH_ALLOWANCE_PX,
                         n_sigma: float = CALIBRATION_SIGMAS) -> dict[tuple[int, int], PairTolerance]:
    """The threshold of every ordered pair (i, j) of a rig at its working ``centre`` (3,) rig mm
    (module docstring); ``rects`` the pairs' rectifications."""
    centre = np.asarray(centre, float)
    e = {k: depth_per_disparity_px(rects[k], centre) for k in pairs}
    cov = {k: surface_covariance(p, centre) for k, p in pairs.items()}
    out = {}
    for i in pairs:
        for j in pairs:
            if i == j:
                continue
            # j's line of sight: from its rectified-left (= clear) camera's centre through the point
            v = centre - pairs[j].left.centre
            v /= np.linalg.norm(v)
            sigma_cal = float(np.sqrt(max(v @ (cov[i] + cov[j]) @ v, 0.0)))
            matching = match_px * float(np.sqrt(0.5 * (e[i] ** 2 + e[j] ** 2)))
            calibration = n_sigma * sigma_cal
            out[(i, j)] = PairTolerance(i, j, matching, calibration, float(np.hypot(matching, calibration)))
    return out
