"""Sub-pixel refinement of a chart's homography by aligning a template of the chart with the image.

mcc places its patch quads from its own chart model fitted to the contours it found, which on
the virtual rig's decoded 320 × 240 frames is 1–7 px off the true patch grid — too much for the
SG's 17 mm patches. The refinement renders a template of the patch grid in chart coordinates —
every patch filled with its value sampled at the current estimate, the gaps with the card's —
and maximises the enhanced correlation coefficient between the template and the image over
homographies (Evangelidis & Psarakis 2008, "Parametric image alignment using enhanced
correlation coefficient maximization", IEEE TPAMI 30(10); ``cv2.findTransformECC``). ECC is
invariant to gain and offset, so the template's approximate card value and the unknown tone
curve do not bias it. Lens distortion remains (a plane through a distorted lens is not exactly
a homography); the patch sampling's inner fraction absorbs it.
"""

from __future__ import annotations

import cv2
import numpy as np

from studio.calibration.geometry import grid_corners_mm, homography_mm_to_px, project_mm
from studio.core.charts import Chart

__all__ = ["refine_corners"]


def _grey(image: np.ndarray) -> np.ndarray:
    img = np.asarray(image, dtype=np.float32)
    if img.dtype == np.uint8:
        img = img / 255.0
    return img if img.ndim == 2 else img.mean(axis=2)


def refine_corners(image: np.ndarray, corners: np.ndarray, chart: Chart, patch_values: np.ndarray, *,
                   iterations: int = 60, eps: float = 1e-5, max_shift: float = 0.8) -> tuple[np.ndarray, float] | None:
    """Refined (4, 2) px corners (TL, TR, BR, BL of the patch grid) and the final ECC, or None.

    ``image``: (H, W, C) or (H, W) float (code values) or uint8. ``corners``: the estimate.
    ``patch_values``: (P,) grey value of each patch (NaN: unknown, filled with the median).
    Returns None when ECC does not converge or moves a corner by more than ``max_shift`` patch
    pitches. ECC may lock onto a grid shifted by one patch; the caller checks the result's
    patches against the chart (:func:`studio.calibration.detection.detect_chart` does).
    """
    grey = _grey(image)
    H0 = homography_mm_to_px(chart, corners)
    # template resolution ≈ the image's at the chart (px per mm), at least 1 px per mm
    ppm = float(np.sqrt(cv2.contourArea(np.asarray(corners, np.float32)) /
                        np.prod(grid_corners_mm(chart)[1] * 2)))
    ppm = max(ppm, 1.0)
    gc = grid_corners_mm(chart)
    gap = chart.pitch_mm - chart.patch_mm
    half_w, half_h = gc[1, 0] + gap / 2, gc[0, 1] + gap / 2
    w, h = int(np.ceil(2 * half_w * ppm)), int(np.ceil(2 * half_h * ppm))
    # template texel (u, v) → chart mm: x = (u + 0.5)/ppm − half_w, y = half_h − (v + 0.5)/ppm
    A = np.array([[1 / ppm, 0, 0.5 / ppm - half_w], [0, -1 / ppm, half_h - 0.5 / ppm], [0, 0, 1]])
    uu, vv = np.meshgrid(np.arange(w), np.arange(h))
    x = (uu + 0.5) / ppm - half_w
    y = half_h - (vv + 0.5) / ppm
    j = np.floor(x / chart.pitch_mm + chart.cols / 2).astype(int)
    i = np.floor(chart.rows / 2 - y / chart.pitch_mm).astype(int)
    jc, ic = np.clip(j, 0, chart.cols - 1), np.clip(i, 0, chart.rows - 1)
    cx = (jc - (chart.cols - 1) / 2) * chart.pitch_mm
    cy = ((chart.rows - 1) / 2 - ic) * chart.pitch_mm
    inside = (np.abs(x - cx) <= chart.patch_mm / 2) & (np.abs(y - cy) <= chart.patch_mm / 2)
    vals = np.asarray(patch_values, dtype=np.float64)
    vals = np.where(np.isfinite(vals), vals, np.nanmedian(vals) if np.isfinite(vals).any() else 0.5)
    # the card between patches: the darkest a patch gets is about the card (a black card)
    card = float(min(np.nanmin(vals), np.percentile(grey, 2)))
    template = np.where(inside, vals[ic * chart.cols + jc], card).astype(np.float32)
    template = cv2.GaussianBlur(template, (0, 0), 0.7)
    warp = (H0 @ A).astype(np.float32)
    warp /= warp[2, 2]
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, iterations, eps)
    target = grey.astype(np.float32)
    # coarse to fine: a wide pre-blur first widens ECC's capture range (mcc can be ~10 px off),
    # the light one then gives the sub-pixel fit
    try:
        for blur in (9, 3):
            ecc, warp = cv2.findTransformECC(template, target, warp, cv2.MOTION_HOMOGRAPHY, criteria, None, blur)
    except cv2.error:
        return None
    H1 = warp.astype(np.float64) @ np.linalg.inv(A)
    new = project_mm(H1, gc)
    if not np.all(np.isfinite(new)) or np.max(np.linalg.norm(new - corners, axis=1)) > max_shift * chart.pitch_mm * ppm:
        return None
    return new, float(ecc)
