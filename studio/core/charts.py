"""Colour charts with real reflectance spectra, for the radiometric calibration captures.

* ``colorchecker24`` — the ColorChecker Classic: 24 patches (4 × 6) with the spectra
  colour-science ships as "ColorChecker N Ohta" (Ohta's measurements; ISO 17321-1), in the
  standard order (dark skin … black), 40 mm patches on a 279 × 216 mm black card.
* ``sg140`` — an SG-like 140-patch chart (10 × 14, 17 mm patches, same card size): real measured
  reflectances from the RAW to ACES v1 training set of 190 patches (Dyer et al. 2017, shipped by
  colour-science as ``read_training_data_rawtoaces_v1``), of which 140 are chosen by
  farthest-point sampling in reflectance space (starting from the lightest neutral) so the chart
  spans as many spectral directions as 140 patches can; the outer ring holds the most neutral
  ones, as on the real SG.

Spectra are resampled to the studio's 33 bands (400–720 nm) and clipped to [0, 1].
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from studio.core.spectra import resample

__all__ = ["Chart", "chart", "CHART_NAMES", "BLACK_CARD_REFLECTANCE"]

CHART_NAMES = ("colorchecker24", "sg140")
BLACK_CARD_REFLECTANCE = 0.035


@dataclass(frozen=True)
class Chart:
    """A chart: patch spectra (P, 33), names, grid (rows, cols), geometry in mm."""

    name: str
    spectra: np.ndarray
    patch_names: tuple[str, ...]
    rows: int
    cols: int
    width_mm: float
    height_mm: float
    patch_mm: float
    pitch_mm: float

    def patch_centres_mm(self) -> np.ndarray:
        """(P, 2) patch centres in chart mm (x right, y up, origin at the chart's centre)."""
        j, i = np.meshgrid(np.arange(self.cols), np.arange(self.rows))
        x = (j - (self.cols - 1) / 2) * self.pitch_mm
        y = ((self.rows - 1) / 2 - i) * self.pitch_mm
        return np.stack([x.ravel(), y.ravel()], axis=1)

    def label_image(self, px_per_mm: float) -> np.ndarray:
        """(h, w) int32 patch index per texel (−1 on the card), row 0 = the chart's top."""
        w = int(round(self.width_mm * px_per_mm))
        h = int(round(self.height_mm * px_per_mm))
        yy, xx = np.mgrid[0:h, 0:w]
        x = (xx + 0.5) / px_per_mm - self.width_mm / 2
        y = self.height_mm / 2 - (yy + 0.5) / px_per_mm
        j = np.floor(x / self.pitch_mm + self.cols / 2).astype(int)
        i = np.floor(self.rows / 2 - y / self.pitch_mm).astype(int)
        ok = (j >= 0) & (j < self.cols) & (i >= 0) & (i < self.rows)
        cx = (np.clip(j, 0, self.cols - 1) - (self.cols - 1) / 2) * self.pitch_mm
        cy = ((self.rows - 1) / 2 - np.clip(i, 0, self.rows - 1)) * self.pitch_mm
        inside = ok & (np.abs(x - cx) <= self.patch_mm / 2) & (np.abs(y - cy) <= self.patch_mm / 2)
        return np.where(inside, i * self.cols + j, -1).astype(np.int32)


def _colorchecker24() -> Chart:
    import colour

    sds = colour.SDS_COLOURCHECKERS["ColorChecker N Ohta"]
    names = tuple(sds.keys())
    spectra = np.stack([np.clip(resample(sd.wavelengths, sd.values), 0, 1) for sd in sds.values()])
    return Chart("colorchecker24", spectra, names, 4, 6, 279.4, 215.9, 40.0, 45.5)


def _sg140() -> Chart:
    from colour.characterisation import read_training_data_rawtoaces_v1

    msds = read_training_data_rawtoaces_v1()
    all_spectra = np.clip(resample(msds.wavelengths, msds.values), 0.0, 1.0).T  # (190, 33)
    labels = list(msds.labels)
    # farthest-point sampling from the lightest, most neutral patch
    chroma = all_spectra.std(axis=1) / np.maximum(all_spectra.mean(axis=1), 1e-6)
    start = int(np.argmax(all_spectra.mean(axis=1) - chroma))
    chosen = [start]
    d = np.linalg.norm(all_spectra - all_spectra[start], axis=1)
    while len(chosen) < 140:
        k = int(np.argmax(d))
        chosen.append(k)
        d = np.minimum(d, np.linalg.norm(all_spectra - all_spectra[k], axis=1))
    sel = all_spectra[chosen]
    sel_names = [labels[k] for k in chosen]
    # outer ring (44 positions of 10 × 14) ← the most neutral patches, ordered light to dark
    rows, cols = 10, 14
    ring = [(i, j) for i in range(rows) for j in range(cols) if i in (0, rows - 1) or j in (0, cols - 1)]
    chroma_sel = sel.std(axis=1) / np.maximum(sel.mean(axis=1), 1e-6)
    by_neutral = list(np.argsort(chroma_sel))
    ring_idx = sorted(by_neutral[:len(ring)], key=lambda k: -sel[k].mean())
    inner_idx = [k for k in range(140) if k not in set(ring_idx)]
    order = np.empty(rows * cols, dtype=int)
    inner_pos = [(i, j) for i in range(rows) for j in range(cols) if (i, j) not in set(ring)]
    for (i, j), k in zip(ring, ring_idx):
        order[i * cols + j] = k
    for (i, j), k in zip(inner_pos, inner_idx):
        order[i * cols + j] = k
    return Chart("sg140", sel[order], tuple(sel_names[k] for k in order), rows, cols, 279.4, 215.9, 17.0, 19.5)


@lru_cache(maxsize=None)
def chart(name: str) -> Chart:
    """A chart by name (:data:`CHART_NAMES`)."""
    if name == "colorchecker24":
        return _colorchecker24()
    if name == "sg140":
        return _sg140()
    raise KeyError(f"unknown chart {name!r}; known: {', '.join(CHART_NAMES)}")
