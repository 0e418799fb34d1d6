"""From a rectified pair's disparities to a dual-colour point cloud in the rig frame (mm).

Rectified-left coordinates of pixel (x, y) with disparity d: ``Z = f·B / (d − (cx₁ − cx₂))``,
``X = (x − cx₁)·Z/f``, ``Y = (y − cy)·Z/f`` (the rectified cameras' projections, OpenCV's Q
matrix); then ``X_rig = R_leftᵀ·(R1ᵀ·X − t_left)``. Normals are those of the point map smoothed
over a few pixels (a face's normal varies over millimetres, the disparity's noise over pixels),
oriented toward the clear camera. The clear colour is the left view's pixel, the filtered colour
the right view sampled at ``x − d`` (bilinear, linear RGB).
"""

from __future__ import annotations

import cv2
import numpy as np

from studio.reconstruct.cloud import DualColourCloud
from studio.reconstruct.rectify import Rectification

__all__ = ["point_map", "disparity_to_cloud"]


def point_map(rect: Rectification, disparity: np.ndarray) -> np.ndarray:
    """(H, W, 3) float64 rectified-left coordinates (mm) of a disparity map (NaN where none)."""
    h, w = disparity.shape
    z = rect.depth_of_disparity(disparity)
    f, cx, cy = rect.focal, rect.P1[0, 2], rect.P1[1, 2]
    xs = np.arange(w, dtype=np.float64)[None, :]
    ys = np.arange(h, dtype=np.float64)[:, None]
    return np.stack([(xs - cx) * z / f, (ys - cy) * z / f, z], axis=-1)


def _normals(pm: np.ndarray, smooth_px: float) -> np.ndarray:
    """Unit normals (H, W, 3) of a point map (rectified-left frame), facing the camera (−z)."""
    ok = np.isfinite(pm[..., 2])
    filled = np.where(ok[..., None], pm, 0.0).astype(np.float32)
    wsum = cv2.GaussianBlur(ok.astype(np.float32), (0, 0), smooth_px)
    sm = cv2.GaussianBlur(filled, (0, 0), smooth_px) / np.maximum(wsum, 1e-6)[..., None]
    dx = np.zeros_like(sm)
    dy = np.zeros_like(sm)
    dx[:, 1:-1] = sm[:, 2:] - sm[:, :-2]
    dy[1:-1] = sm[2:] - sm[:-2]
    n = np.cross(dx, dy)
    n /= np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), 1e-12)
    flip = (n * sm).sum(-1) > 0  # the camera is at the origin: normals point back toward it
    n[flip] *= -1
    return n


def disparity_to_cloud(rect: Rectification, disparity: np.ndarray, confidence: np.ndarray,
                       left_rgb: np.ndarray, right_rgb: np.ndarray, *, min_confidence: float = 0.0,
                       normal_smooth_px: float = 3.0) -> DualColourCloud:
    """The pair's dual-colour cloud.

    ``disparity``, ``confidence`` (H, W) on the rectified-left grid; ``left_rgb``, ``right_rgb``
    (H, W, 3) the rectified linear views. Points with confidence ≤ ``min_confidence`` are left out.
    """
    pm = point_map(rect, disparity)
    keep = np.isfinite(pm[..., 2]) & (confidence > min_confidence)
    nrm = _normals(pm, normal_smooth_px)
    ys, xs = np.nonzero(keep)
    pts_rect = pm[ys, xs]
    pts = rect.to_rig(pts_rect)
    R_to_rig = rect.pair.left.R.T @ rect.R1.T  # rectified-left directions → rig directions
    normals = nrm[ys, xs] @ R_to_rig.T
    clear = np.asarray(left_rgb, np.float32)[ys, xs]
    d = disparity[ys, xs]
    mx = (xs - d).astype(np.float32).reshape(-1, 1)
    my = ys.astype(np.float32).reshape(-1, 1)
    filt = np.empty((len(ys), 3), np.float32)
    for k in range(0, len(ys), 30000):  # remap maps must stay below 32767 rows
        filt[k:k + 30000] = cv2.remap(np.ascontiguousarray(right_rgb, np.float32), mx[k:k + 30000], my[k:k + 30000],
                                      cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE).reshape(-1, 3)
    src = rect.map_left[ys, xs]
    return DualColourCloud(pts.astype(np.float32), normals.astype(np.float32), clear, filt,
                           np.asarray(confidence, np.float32)[ys, xs],
                           np.full(len(ys), rect.pair.index, np.int16), src.astype(np.float32))
