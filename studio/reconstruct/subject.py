"""Where the subject is in a view: the lit face against the dark backdrop.

Under the strobe only the face (and a dim backdrop) is lit, so the subject is the bright region of
the image. The threshold is Otsu's (1979, "A threshold selection method from gray-level
histograms", IEEE SMC 9:62) on the logarithm of the luminance — in log space a darker shadowed
cheek and a bright forehead are one class against the backdrop; the mask is then closed, its holes
(eyes, nostrils, brows) filled and only the largest region kept. The mask only bounds the work:
whatever it lets through must still match, be left-right consistent and agree with the other pairs.
"""

from __future__ import annotations

import cv2
import numpy as np
from scipy import ndimage

__all__ = ["subject_mask", "luminance"]

#: Rec. 709 luminance weights of linear RGB
LUMA_WEIGHTS = np.array([0.2126, 0.7152, 0.0722], np.float32)


def luminance(linear_rgb: np.ndarray) -> np.ndarray:
    """Rec. 709 luminance (H, W) float32 of a linear RGB image (H, W, 3)."""
    return np.ascontiguousarray(np.asarray(linear_rgb, np.float32) @ LUMA_WEIGHTS)


def subject_mask(lum: np.ndarray, valid: np.ndarray | None = None, min_fraction: float = 0.002) -> np.ndarray:
    """(H, W) bool mask of the subject in a luminance image (see the module docstring).

    ``valid`` (H, W) bool limits it (e.g. the rectified view's inside); a view where nothing
    brighter than the backdrop covers ``min_fraction`` of the pixels gives an empty mask.
    """
    h, w = lum.shape
    valid = np.ones((h, w), bool) if valid is None else np.asarray(valid, bool)
    smooth = cv2.GaussianBlur(np.asarray(lum, np.float32), (0, 0), 1.5)
    vals = smooth[valid]
    vals = vals[vals > 0]
    if vals.size < 100:
        return np.zeros((h, w), bool)
    logv = np.log(np.maximum(smooth, 1e-4))
    lo, hi = np.percentile(np.log(vals), [0.5, 99.5])
    if hi - lo < 0.5:  # no contrast: a black, blown-out or uniform frame
        return np.zeros((h, w), bool)
    scaled = np.clip((logv - lo) / (hi - lo) * 255.0, 0, 255).astype(np.uint8)
    t, _ = cv2.threshold(scaled[valid].reshape(1, -1), 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    mask = (scaled > t) & valid
    k = np.ones((5, 5), np.uint8)
    mask = cv2.morphologyEx(mask.astype(np.uint8), cv2.MORPH_CLOSE, k).astype(bool)
    mask = ndimage.binary_fill_holes(mask)
    lab, n = ndimage.label(mask)
    if n == 0:
        return np.zeros((h, w), bool)
    sizes = ndimage.sum(mask, lab, index=np.arange(1, n + 1))
    best = int(np.argmax(sizes)) + 1
    if sizes[best - 1] < min_fraction * h * w:
        return np.zeros((h, w), bool)
    return (lab == best) & valid
