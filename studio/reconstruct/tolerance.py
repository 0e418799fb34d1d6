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
  geometric calibration gives each camera's 1σ parameter uncertainties
  (:class:`studio.calibration.geometric.CameraGeometry.sigma`: ``rx ry rz`` rad, the rotation
  vector of rig → camera; ``tx ty tz`` mm; ``fx fy cx cy`` px); :func:`surface_covariance`
  propagates them to first order (central differences: each parameter moved by ±σ, the point at
  the working centre re-triangulated from its unchanged pixels — the linearised error
  propagation of Hartley & Zisserman 2004, §5.2 / §12.6) into the covariance of the pair's
  surface point, and ``σ_cal,ij`` is the standard deviation of the difference of the two pairs'
  points along *j*'s line of sight. Parameters are taken as independent (the store keeps only
  marginal σ: correlations are unknown). ``n_σ`` = :data:`CALIBRATION_SIGMAS`. Cameras without σ
  (the virtual rig's true cameras) contribute nothing.

The threshold is computed once per rig (it depends on the cameras only) and stated in the
reconstruction's summary next to the measured agreement.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from studio.reconstruct.cameras import Camera, StereoPair

__all__ = ["MATCH_ALLOWANCE_PX", "CALIBRATION_SIGMAS", "PairTolerance", "depth_per_disparity_px",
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
_INTR = ("fx", "fy", "cx", "cy")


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


def _perturbed(cam: Camera, name: str, delta: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(K, R, t) of ``cam`` with parameter ``name`` moved by ``delta`` (its units)."""
    K, R, t = cam.K.astype(float).copy(), cam.R.astype(float), cam.t.astype(float).copy()
    if name in _ROT:
        rv = Rotation.from_matrix(R).as_rotvec()
        rv[_ROT.index(name)] += delta
        R = Rotation.from_rotvec(rv).as_matrix()
    elif name in _TRANS:
        t[_TRANS.index(name)] += delta
    else:
        r, c = {"fx": (0, 0), "fy": (1, 1), "cx": (0, 2), "cy": (1, 2)}[name]
        K[r, c] += delta
    return K, R, t


def _ray(K: np.ndarray, R: np.ndarray, t: np.ndarray, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(centre, unit direction) in the rig frame of pinhole pixel ``uv`` (2,)."""
    d = R.T @ np.linalg.solve(K, np.array([uv[0], uv[1], 1.0]))
    return -R.T @ t, d / np.linalg.norm(d)


def _midpoint(c1, d1, c2, d2) -> np.ndarray:
    """The point halfway between two rays where they pass closest (the linear triangulation)."""
    A = np.stack([d1, -d2], 1)
    s = np.linalg.lstsq(A, c2 - c1, rcond=None)[0]
    return 0.5 * ((c1 + s[0] * d1) + (c2 + s[1] * d2))


def _pixel(K, R, t, X) -> np.ndarray:
    x = K @ (R @ X + t)
    return x[:2] / x[2]


def surface_covariance(pair: StereoPair, point: np.ndarray) -> np.ndarray:
    """(3, 3) mm² covariance of the point a pair triangulates at rig ``point`` (3,) mm, from its two
    cameras' calibration σ (module docstring; zeros when neither camera has any)."""
    X0 = np.asarray(point, float)
    cams = (pair.left, pair.right)
    nominal = [(c.K.astype(float), c.R.astype(float), c.t.astype(float)) for c in cams]
    pixels = [_pixel(*n, X0) for n in nominal]
    cov = np.zeros((3, 3))
    for side, cam in enumerate(cams):
        for name in _ROT + _TRANS + _INTR:
            s = float(cam.sigma.get(name, 0.0) or 0.0)
            if not np.isfinite(s) or s <= 0:
                continue
            moved = []
            for sign in (1.0, -1.0):
                models = list(nominal)
                models[side] = _perturbed(cam, name, sign * s)
                rays = [_ray(*models[k], pixels[k]) for k in (0, 1)]
                moved.append(_midpoint(*rays[0], *rays[1]))
            dX = 0.5 * (moved[0] - moved[1])
            cov += np.outer(dX, dX)
    return cov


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
