"""Chart geometry in the image: where the patch grid's corners are, the homography from chart
millimetres to image pixels, and each patch's sampling square.

Conventions (those of :mod:`studio.core.charts`): chart mm with x to the right, y up, origin at
the chart's centre, as printed. The *patch grid's outer corners* are the corners of the
rectangle that just encloses all patches (outer edges of the corner patches), listed top-left,
top-right, bottom-right, bottom-left of the chart as printed — the four points a supervisor
clicks. Image pixels: x right, y down, pixel centres at integer coordinates (OpenCV).
"""

from __future__ import annotations

import cv2
import numpy as np

from studio.core.charts import Chart

__all__ = ["grid_corners_mm", "homography_mm_to_px", "project_mm", "patch_sample_points"]


def grid_corners_mm(chart: Chart) -> np.ndarray:
    """(4, 2) chart mm of the patch grid's outer corners: TL, TR, BR, BL."""
    hw = (chart.cols - 1) / 2 * chart.pitch_mm + chart.patch_mm / 2
    hh = (chart.rows - 1) / 2 * chart.pitch_mm + chart.patch_mm / 2
    return np.array([[-hw, hh], [hw, hh], [hw, -hh], [-hw, -hh]], dtype=np.float64)


def homography_mm_to_px(chart: Chart, corners_px: np.ndarray) -> np.ndarray:
    """(3, 3) homography taking chart mm to image px, from the grid's four corners (4, 2) px."""
    c = np.asarray(corners_px, dtype=np.float64).reshape(4, 2)
    return cv2.getPerspectiveTransform(grid_corners_mm(chart).astype(np.float32), c.astype(np.float32))


def project_mm(H: np.ndarray, points_mm: np.ndarray) -> np.ndarray:
    """(N, 2) image px of chart points (N, 2) mm through homography ``H``."""
    p = np.asarray(points_mm, dtype=np.float64).reshape(-1, 2)
    q = np.c_[p, np.ones(len(p))] @ np.asarray(H, dtype=np.float64).T
    return q[:, :2] / q[:, 2:3]


def patch_sample_points(chart: Chart, inner_fraction: float, step_mm: float) -> np.ndarray:
    """(P, M, 2) chart mm of a regular grid of sample points inside each patch.

    The points cover the central ``inner_fraction`` of each patch's side (0.5: the middle half),
    ``step_mm`` apart — away from the patch edges, where blur mixes in the card and the
    neighbours, and where a small error in the corners (lens distortion, a click) lands first.
    """
    if not 0.0 < inner_fraction <= 1.0:
        raise ValueError(f"inner_fraction must be in (0, 1], got {inner_fraction}")
    half = chart.patch_mm * inner_fraction / 2
    n = max(2, int(np.ceil(2 * half / step_mm)) + 1)
    t = np.linspace(-half, half, n)
    gx, gy = np.meshgrid(t, t)
    offsets = np.stack([gx.ravel(), gy.ravel()], axis=1)                 # (M, 2)
    return chart.patch_centres_mm()[:, None, :] + offsets[None, :, :]    # (P, M, 2)
