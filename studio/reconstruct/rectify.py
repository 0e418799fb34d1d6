"""Rectification of a stereo pair: both views resampled so that epipolar lines are image rows.

The rotations are OpenCV's :func:`cv2.stereoRectify` (Bouguet's algorithm: each camera turned
half of the relative rotation, then both aligned with the baseline). The rectified cameras keep
the original focal length (the mean of the pair's) so that matching runs at the cameras' own
sampling — neither zoomed in (interpolated detail that is not there) nor out (lost detail) — and
each view keeps its own principal point column, chosen so that its whole image fits: disparities
then carry the offset ``cx_left − cx_right`` that :attr:`Rectification.Q` accounts for.

Rectified coordinates: x right along the baseline, y down, z forward (the left rectified camera's
frame, ``x_rect = R1 · x_left_camera``). Disparity ``d = x_left − x_right`` (px); depth
``Z = f·B / (d − (cx_left − cx_right))`` mm.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from studio.reconstruct.cameras import Camera, StereoPair

__all__ = ["Rectification", "rectify_pair", "working_centre"]


@dataclass
class Rectification:
    """The rectified pair (OpenCV's stereoRectify outputs plus the resampling maps).

    ``R1``, ``R2`` (3, 3): camera → rectified rotations; ``P1``, ``P2`` (3, 4) rectified
    projections (P2[0, 3] = f·Tx, Tx < 0 mm for a right camera to the right); ``Q`` (4, 4)
    (x, y, d, 1) → homogeneous rectified-left coordinates (mm); ``size`` (width, height) of both
    rectified images; ``map_left``/``map_right`` (H, W, 2) float32 source pixel of every
    rectified pixel.
    """

    pair: StereoPair
    R1: np.ndarray
    R2: np.ndarray
    P1: np.ndarray
    P2: np.ndarray
    Q: np.ndarray
    size: tuple[int, int]
    map_left: np.ndarray
    map_right: np.ndarray

    @property
    def focal(self) -> float:
        return float(self.P1[0, 0])

    @property
    def baseline(self) -> float:
        """Baseline (mm, > 0)."""
        return float(-self.P2[0, 3] / self.P2[0, 0])

    @property
    def disparity_offset(self) -> float:
        """``cx_left − cx_right`` (px): the disparity of a point at infinity."""
        return float(self.P1[0, 2] - self.P2[0, 2])

    def disparity_of_depth(self, z_mm) -> np.ndarray:
        """Disparity (px) of rectified depth ``z_mm``."""
        return self.focal * self.baseline / np.asarray(z_mm, dtype=np.float64) + self.disparity_offset

    def depth_of_disparity(self, d_px) -> np.ndarray:
        """Rectified depth (mm) of disparity ``d_px`` (NaN where d is at or beyond infinity)."""
        dd = np.asarray(d_px, dtype=np.float64) - self.disparity_offset
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(dd > 1e-6, self.focal * self.baseline / dd, np.nan)

    def remap(self, image: np.ndarray, side: str, interpolation: int = cv2.INTER_CUBIC) -> np.ndarray:
        """Resample one view (H0, W0[, C]) into the rectified frame (H, W[, C]); outside → 0."""
        m = self.map_left if side == "left" else self.map_right
        img = np.ascontiguousarray(image, dtype=np.float32)
        return cv2.remap(img, m[..., 0], m[..., 1], interpolation, borderMode=cv2.BORDER_CONSTANT, borderValue=0)

    def valid(self, side: str) -> np.ndarray:
        """(H, W) bool: rectified pixels whose source lies inside the original image (with a
        margin of 2 px, where cubic interpolation would reach outside)."""
        m = self.map_left if side == "left" else self.map_right
        cam = self.pair.left if side == "left" else self.pair.right
        x, y = m[..., 0], m[..., 1]
        return (x >= 2) & (y >= 2) & (x <= cam.width - 3) & (y <= cam.height - 3)

    def to_rig(self, points_rect: np.ndarray) -> np.ndarray:
        """Rectified-left coordinates (N, 3) mm → rig frame (N, 3) mm."""
        left = self.pair.left
        x_cam = np.asarray(points_rect, dtype=np.float64) @ self.R1    # R1ᵀ·x
        return (x_cam - left.t) @ left.R                                # Rᵀ·(x − t)

    def from_rig(self, points_rig: np.ndarray) -> np.ndarray:
        """Rig points (N, 3) mm → rectified-left coordinates (N, 3) mm."""
        return self.pair.left.to_camera(points_rig) @ self.R1.T


def _rectified_extent(cam: Camera, R: np.ndarray, f: float, samples: int = 64) -> tuple[float, float, float, float]:
    """x/y extent (min x, max x, min y, max y) of the image border seen by a rectified camera
    with focal ``f`` and principal point (0, 0)."""
    w, h = cam.width, cam.height
    t = np.linspace(0.0, 1.0, samples)
    border = np.concatenate([np.c_[t * (w - 1), np.zeros_like(t)], np.c_[t * (w - 1), np.full_like(t, h - 1)],
                             np.c_[np.zeros_like(t), t * (h - 1)], np.c_[np.full_like(t, w - 1), t * (h - 1)]])
    norm = cv2.undistortPoints(border.reshape(-1, 1, 2), cam.K, cam.dist).reshape(-1, 2)
    rays = np.c_[norm, np.ones(len(norm))] @ R.T
    p = f * rays[:, :2] / rays[:, 2:3]
    return float(p[:, 0].min()), float(p[:, 0].max()), float(p[:, 1].min()), float(p[:, 1].max())


def rectify_pair(pair: StereoPair, max_size: tuple[int, int] | None = None) -> Rectification:
    """Rectify a pair (see the module docstring).

    The rectified images are as tall as the rows both views see and as wide as the wider view;
    ``max_size`` (width, height) caps them (default: 1.25× the left camera's size).
    """
    left, right = pair.left, pair.right
    R, T = pair.relative_pose()
    R1, R2, _, _, _, _, _ = cv2.stereoRectify(left.K, left.dist, right.K, right.dist, left.size, R, T.reshape(3, 1),
                                              flags=0, alpha=-1)
    f = float(np.mean([left.K[0, 0], left.K[1, 1], right.K[0, 0], right.K[1, 1]]))
    lx0, lx1, ly0, ly1 = _rectified_extent(left, R1, f)
    rx0, rx1, ry0, ry1 = _rectified_extent(right, R2, f)
    y0, y1 = max(ly0, ry0), min(ly1, ry1)            # rows both views see
    cap = max_size or (int(left.width * 1.25), int(left.height * 1.25))
    width = int(min(np.ceil(max(lx1 - lx0, rx1 - rx0)) + 1, cap[0]))
    height = int(min(np.ceil(y1 - y0) + 1, cap[1]))
    cy = -y0 - max(0.0, (y1 - y0 + 1 - height) / 2)
    # each view's principal point column centres its own extent in the common width
    cx1 = -lx0 - ((lx1 - lx0 + 1) - width) / 2
    cx2 = -rx0 - ((rx1 - rx0 + 1) - width) / 2
    # the right camera's centre in rectified-left coordinates is (B, 0, 0); Tx = −B
    c_right_rect = R1 @ (-R.T @ T)
    Tx = -float(c_right_rect[0])
    P1 = np.array([[f, 0, cx1, 0], [0, f, cy, 0], [0, 0, 1, 0]], dtype=np.float64)
    P2 = np.array([[f, 0, cx2, Tx * f], [0, f, cy, 0], [0, 0, 1, 0]], dtype=np.float64)
    Q = np.array([[1, 0, 0, -cx1], [0, 1, 0, -cy], [0, 0, 0, f], [0, 0, -1.0 / Tx, (cx1 - cx2) / Tx]],
                 dtype=np.float64)
    size = (width, height)
    m1 = cv2.initUndistortRectifyMap(left.K, left.dist, R1, P1[:, :3], size, cv2.CV_32FC1)
    m2 = cv2.initUndistortRectifyMap(right.K, right.dist, R2, P2[:, :3], size, cv2.CV_32FC1)
    return Rectification(pair, R1, R2, P1, P2, Q, size, np.dstack(m1), np.dstack(m2))


def working_centre(cameras: list[Camera]) -> np.ndarray:
    """The point (3,) rig mm closest (least squares) to every camera's optical axis: where the
    rig looks, i.e. where the subject sits. Needs ≥ 2 non-parallel axes."""
    A = np.zeros((3, 3))
    b = np.zeros(3)
    for cam in cameras:
        d = cam.view_direction()
        P = np.eye(3) - np.outer(d, d)
        A += P
        b += P @ cam.centre
    return np.linalg.solve(A, b)
