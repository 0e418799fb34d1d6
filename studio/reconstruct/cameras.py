"""The camera model reconstruction works with, and the rig's stereo pairs.

One small dataclass, :class:`Camera`, holds what stereo needs of a calibrated camera — the
OpenCV pinhole + distortion model (Bradski & Kaehler, *Learning OpenCV*, ch. 11; Zhang 2000) —
whatever produced it: the virtual rig's truth while geometric calibration does not exist, the
geometric calibration (``studio.calibration.geometric.CameraGeometry``) once it does. The
conversion happens in one place, :mod:`studio.reconstruct.sources`.

Conventions (those of docs/interfaces: the geometric calibration's contract):
``x_camera = R · X_rig + t`` (mm), OpenCV camera axes (x right, y down, z forward), pixel centres
at integer coordinates, distortion coefficients in OpenCV's order (k1, k2, p1, p2[, k3, ...]).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

__all__ = ["Camera", "StereoPair", "pairs_of"]


@dataclass(frozen=True)
class Camera:
    """A calibrated camera of the rig.

    ``K`` (3, 3) px; ``dist`` (n,) OpenCV order; ``R`` (3, 3) and ``t`` (3,) mm rig → camera;
    ``size`` (width, height) px; ``pair`` the stereo pair it belongs to, ``side`` "left" (the
    clear camera) or "right"; ``filtered`` whether a colour filter sits in front of it; ``sigma``
    the calibration's 1σ uncertainties by name (``rx ry rz`` rad, ``tx ty tz`` mm, ``fx fy cx cy``
    px) and its pair's board-triangulation RMS (``pair_triangulation_rms_mm``); empty for exact
    cameras — what the cross-check's threshold allows for (:mod:`studio.reconstruct.tolerance`).
    """

    id: str
    K: np.ndarray
    dist: np.ndarray
    R: np.ndarray
    t: np.ndarray
    size: tuple[int, int]
    pair: int
    side: str
    filtered: bool = False
    sigma: dict = field(default_factory=dict)

    @property
    def centre(self) -> np.ndarray:
        """Camera centre (3,) in rig mm."""
        return -self.R.T @ self.t

    @property
    def width(self) -> int:
        return int(self.size[0])

    @property
    def height(self) -> int:
        return int(self.size[1])

    def to_camera(self, points: np.ndarray) -> np.ndarray:
        """Rig points (N, 3) mm → camera coordinates (N, 3) mm."""
        return np.asarray(points, dtype=np.float64).reshape(-1, 3) @ self.R.T + self.t

    def project(self, points: np.ndarray) -> np.ndarray:
        """Pixel coordinates (N, 2) (distortion applied) of rig points (N, 3) mm."""
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        if len(pts) == 0:
            return np.zeros((0, 2))
        rvec, _ = cv2.Rodrigues(np.asarray(self.R, dtype=np.float64))
        px, _ = cv2.projectPoints(pts, rvec, np.asarray(self.t, dtype=np.float64), self.K, self.dist)
        return px.reshape(-1, 2)

    def view_direction(self) -> np.ndarray:
        """Unit optical axis (3,) in the rig frame."""
        return self.R[2] / np.linalg.norm(self.R[2])


@dataclass(frozen=True)
class StereoPair:
    """One binocular pair: the clear (left) and the filtered (right) camera."""

    index: int
    left: Camera
    right: Camera

    @property
    def baseline_mm(self) -> float:
        return float(np.linalg.norm(self.left.centre - self.right.centre))

    def relative_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """(R, T) with ``x_right = R · x_left + T`` (mm), as :func:`cv2.stereoRectify` takes them."""
        R = self.right.R @ self.left.R.T
        T = self.right.t - R @ self.left.t
        return R, T


def pairs_of(cameras: dict[str, Camera]) -> tuple[dict[int, StereoPair], list[str]]:
    """The complete pairs of a camera set, and a message for each pair that is incomplete.

    A pair needs one left and one right camera; a pair missing one (a camera without geometric
    calibration) is named in the messages and left out.
    """
    by_pair: dict[int, dict[str, Camera]] = {}
    for cam in cameras.values():
        by_pair.setdefault(int(cam.pair), {})[cam.side] = cam
    pairs, problems = {}, []
    for k in sorted(by_pair):
        sides = by_pair[k]
        if "left" in sides and "right" in sides:
            pairs[k] = StereoPair(k, sides["left"], sides["right"])
        else:
            missing = "left" if "left" not in sides else "right"
            have = next(iter(sides.values())).id
            problems.append(f"pair {k}: no {missing} camera with a geometric calibration (have {have})")
    return pairs, problems
