"""Each patch's value: a robust mean of the pixels inside the patch, with its spread and flags.

The patch grid is mapped from chart mm to image px by the homography of the detection's four
corners (a plane seen through a pinhole; lens distortion bends it by a pixel or two at the
image's edges, which the inner fraction absorbs). Inside each patch only the central
``inner_fraction`` of its side is used — away from the edges, where the lens blur mixes in the
card and where a clicked corner errs first — and of those pixels the extreme ``trim`` fraction
at each end is cut per channel before averaging (a trimmed mean: robust to dust, specks and
compression blocks without the bias a median has on quantised codes).

Flags (a patch with any flag other than "ok" is left out by later stages):

* ``"saturated"`` — a channel's trimmed mean ≥ :data:`SATURATED_CODE` (0.97, 247/255) or more
  than 2 % of its pixels ≥ :data:`CLIP_CODE` (0.99): the camera clipped or its knee flattened it;
* ``"dark"`` — the brightest channel < :data:`DARK_CODE` (0.06, 15/255): at the pedestal,
  where quantisation and the unknown toe of the tone curve dominate;
* ``"outside"`` — the patch's sampling square is not wholly inside the image (cropped chart),
  or fewer than :data:`MIN_PIXELS` pixels fall in it.

Values and thresholds are code values in [0, 1] for camera frames; :func:`sample_patches`
also takes single-channel (H, W) images of any unit (the multispectral bands), with the
thresholds given by the caller.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from studio.calibration.geometry import homography_mm_to_px, project_mm
from studio.core.charts import Chart

__all__ = ["PatchSamples", "sample_patches", "SATURATED_CODE", "CLIP_CODE", "DARK_CODE", "MIN_PIXELS",
           "INNER_FRACTION", "TRIM"]

SATURATED_CODE = 0.97
CLIP_CODE = 0.99
DARK_CODE = 0.06
MIN_PIXELS = 4
INNER_FRACTION = 0.5
TRIM = 0.1


@dataclass
class PatchSamples:
    """Per-patch statistics of one image of a chart (P patches, C channels).

    ``mean``, ``std``: (P, C) trimmed mean and standard deviation of the kept pixels, in the
    image's units (code values [0, 1] for camera frames). ``n_pixels``: (P,) pixels in each
    sampling square (before trimming). ``flags``: P strings, "ok" | "saturated" | "dark" |
    "outside". ``centres_px``: (P, 2) image px of the patch centres. ``chart``: its name.
    """

    chart: str
    mean: np.ndarray
    std: np.ndarray
    n_pixels: np.ndarray
    flags: list[str]
    centres_px: np.ndarray

    @property
    def ok(self) -> np.ndarray:
        """(P,) bool: patches usable by later stages."""
        return np.array([f == "ok" for f in self.flags])


def _trimmed(values: np.ndarray, trim: float) -> tuple[np.ndarray, np.ndarray]:
    """Trimmed mean and std per column of (N, C) values (cut ``trim`` of N at each end)."""
    v = np.sort(values, axis=0)
    k = int(np.floor(trim * len(v)))
    kept = v[k:len(v) - k] if len(v) - 2 * k >= 1 else v
    return kept.mean(axis=0), kept.std(axis=0, ddof=1) if len(kept) > 1 else np.zeros(v.shape[1])


def sample_patches(image: np.ndarray, detection, chart: Chart, *, inner_fraction: float = INNER_FRACTION,
                   trim: float = TRIM, saturated: float = SATURATED_CODE, clip: float = CLIP_CODE,
                   dark: float = DARK_CODE) -> PatchSamples:
    """Sample every patch of ``chart`` in ``image`` (H, W, C) or (H, W), located by ``detection``.

    ``detection`` is a :class:`studio.calibration.detection.ChartDetection` (its ``corners``,
    (4, 2) px, TL/TR/BR/BL of the patch grid as printed). Patches are in the chart's order
    (``chart.patch_names``). Thresholds: see the module docstring (same units as ``image``).
    """
    img = np.asarray(image, dtype=np.float32)
    if img.ndim == 2:
        img = img[..., None]
    if img.ndim != 3:
        raise ValueError(f"an image is (H, W) or (H, W, C), got shape {np.shape(image)}")
    if detection.chart != chart.name:
        raise ValueError(f"the detection is of chart {detection.chart}, not {chart.name}")
    h_img, w_img, n_ch = img.shape
    H = homography_mm_to_px(chart, detection.corners)
    half = chart.patch_mm * inner_fraction / 2
    square = np.array([[-half, half], [half, half], [half, -half], [-half, -half]])
    centres_mm = chart.patch_centres_mm()
    centres_px = project_mm(H, centres_mm)
    P = len(centres_mm)
    mean = np.full((P, n_ch), np.nan)
    std = np.full((P, n_ch), np.nan)
    n_pix = np.zeros(P, dtype=np.int64)
    flags: list[str] = []
    for p in range(P):
        quad = project_mm(H, centres_mm[p] + square)                       # (4, 2) px
        x0, y0 = np.floor(quad.min(axis=0)).astype(int)
        x1, y1 = np.ceil(quad.max(axis=0)).astype(int)
        if x0 < 0 or y0 < 0 or x1 >= w_img or y1 >= h_img:
            flags.append("outside")
            continue
        # pixels whose centre lies in the (perspective-distorted) inner square
        mask = np.zeros((y1 - y0 + 1, x1 - x0 + 1), np.uint8)
        cv2.fillConvexPoly(mask, np.rint((quad - [x0, y0]) * 16).astype(np.int32), 1, lineType=cv2.LINE_8,
                           shift=4)
        values = img[y0:y1 + 1, x0:x1 + 1][mask.astype(bool)]             # (N, C)
        n_pix[p] = len(values)
        if len(values) < MIN_PIXELS:
            flags.append("outside")
            continue
        m, s = _trimmed(values.astype(np.float64), trim)
        mean[p], std[p] = m, s
        if np.any(m >= saturated) or np.any((values >= clip).mean(axis=0) > 0.02):
            flags.append("saturated")
        elif np.max(m) < dark:
            flags.append("dark")
        else:
            flags.append("ok")
    return PatchSamples(chart.name, mean, std, n_pix, flags, centres_px)
