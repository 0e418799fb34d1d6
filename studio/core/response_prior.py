"""A prior for camera spectral responses: a PCA basis of measured cameras' sensitivities.

Camera RGB sensitivities of different models are similar in shape: Jiang et al. 2013 ("What is the
space of spectral sensitivity functions for digital color cameras?", IEEE WACV) found that two or
three principal components per channel, computed over 28 cameras, reconstruct a camera's curves
well. colour-science ships three measured cameras, all used here:

* "Nikon 5100 (NPL)" and "Sigma SDMerill (NPL)" (:data:`colour.MSDS_CAMERA_SENSITIVITIES`, UK
  National Physical Laboratory), through :func:`studio.core.library.camera_response`;
* "Canon EOS 5DMark II" — the sensitivities of the RAW to ACES v1 tool (AMPAS; file
  ``CANON_EOS_5DMark_II_RGB_Sensitivities.csv`` of colour-science's ``rawtoaces`` dataset).

Three cameras are far fewer than Jiang's 28, and a test camera must be left out of its own prior,
so the basis is built from each camera's curves *and* copies shifted along the wavelength axis by
a few nm: a shifted peak is the main way units and models of the same sensor design differ
(Jiang et al. 2013, §4), and it makes the first derivative of each curve part of the basis.
All curves are normalised to a peak of 1 first: only a response's shape is known a priori
(its scale is exposure × white balance).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from studio.core import library
from studio.core.spectra import N_BANDS, WAVELENGTHS, resample

__all__ = ["PRIOR_CAMERAS", "known_camera_responses", "ResponseBasis", "response_basis"]

CANON_5D2 = "Canon EOS 5DMark II"
#: The measured cameras the prior can draw on.
PRIOR_CAMERAS = ("Nikon 5100 (NPL)", "Sigma SDMerill (NPL)", CANON_5D2)


def _canon_5d_mark_ii() -> np.ndarray:
    from colour.characterisation.aces_it import ROOT_RESOURCES_RAWTOACES
    from colour.io import read_sds_from_csv_file

    sds = read_sds_from_csv_file(os.path.join(ROOT_RESOURCES_RAWTOACES,
                                              "CANON_EOS_5DMark_II_RGB_Sensitivities.csv"))
    curves = np.stack([resample(sd.wavelengths, sd.values) for sd in (sds["R"], sds["G"], sds["B"])], axis=1)
    curves = np.clip(curves, 0.0, None)
    return curves / curves.max(axis=0, keepdims=True)


@lru_cache(maxsize=None)
def _known(name: str) -> np.ndarray:
    out = _canon_5d_mark_ii() if name == CANON_5D2 else library.camera_response(name)
    out.setflags(write=False)
    return out


def known_camera_responses(exclude: tuple[str, ...] | list[str] = ()) -> dict[str, np.ndarray]:
    """Measured responses (33, 3), peak 1 per channel, of :data:`PRIOR_CAMERAS` minus ``exclude``."""
    unknown = set(exclude) - set(PRIOR_CAMERAS)
    if unknown:
        raise KeyError(f"not a prior camera: {sorted(unknown)}; known: {', '.join(PRIOR_CAMERAS)}")
    return {n: _known(n) for n in PRIOR_CAMERAS if n not in exclude}


@dataclass(frozen=True)
class ResponseBasis:
    """Per channel, an orthonormal basis (33, K_c) of the prior's response shapes.

    ``vectors[c]`` spans the mean shape and the leading principal components of channel ``c``
    (uncentred: the mean is part of the span, so any scale of a prior shape is in it);
    ``explained[c]`` is the fraction of the (uncentred) energy the kept vectors explain.
    """

    vectors: tuple[np.ndarray, np.ndarray, np.ndarray]
    explained: tuple[float, float, float]
    cameras: tuple[str, ...]

    def projector_complement(self, c: int) -> np.ndarray:
        """(33, 33) Q = I − P: the part of a response of channel ``c`` outside the prior's span."""
        v = self.vectors[c]
        return np.eye(N_BANDS) - v @ v.T


def _shifted(curve: np.ndarray, shift_nm: float) -> np.ndarray:
    # end values held outside the grid: the curves are flat (≈0 or a small floor) at the ends
    return np.interp(WAVELENGTHS - shift_nm, WAVELENGTHS, curve)


@lru_cache(maxsize=32)
def _basis(cameras: tuple[str, ...], shifts: tuple[float, ...], energy: float, max_vectors: int) -> ResponseBasis:
    responses = known_camera_responses(tuple(n for n in PRIOR_CAMERAS if n not in cameras))
    vecs, expl = [], []
    for c in range(3):
        shapes = np.stack([_shifted(r[:, c], s) for r in responses.values() for s in shifts], axis=1)
        shapes /= np.linalg.norm(shapes, axis=0, keepdims=True)
        u, s, _ = np.linalg.svd(shapes, full_matrices=False)
        frac = np.cumsum(s ** 2) / np.sum(s ** 2)
        k = int(min(max_vectors, np.searchsorted(frac, energy) + 1))
        vecs.append(u[:, :k].copy())
        expl.append(float(frac[k - 1]))
    return ResponseBasis(tuple(vecs), tuple(expl), cameras)


def response_basis(exclude: tuple[str, ...] | list[str] = (), *, shifts_nm=(-8.0, -4.0, 0.0, 4.0, 8.0),
                   energy: float = 0.999, max_vectors: int = 4) -> ResponseBasis:
    """The prior's basis from the measured cameras except ``exclude`` (names of
    :data:`PRIOR_CAMERAS`; leave a test camera out of its own prior).

    Parameters
    ----------
    shifts_nm : wavelength shifts (nm) of every measured curve added to the set before the SVD.
    energy : keep the fewest vectors (≤ ``max_vectors``) explaining this fraction of the energy.
    """
    names = tuple(n for n in PRIOR_CAMERAS if n not in set(exclude))
    if not names:
        raise ValueError("the response prior needs at least one measured camera")
    known_camera_responses(tuple(exclude))  # validates the names
    return _basis(names, tuple(float(s) for s in shifts_nm), float(energy), int(max_vectors))
