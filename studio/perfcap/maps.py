"""Chromophore maps per flash in the shared atlas, through each texel's contributing pair's model.

Per valid texel, the six primaries (clear RGB + filtered RGB of the pair that contributed it,
:mod:`studio.perfcap.texture`) are inverted by the chromophore core
(:func:`studio.core.chromophores.invert`) with that pair's calibrated six-primary model
(:func:`studio.calibration.pipeline.pair_model`; a pair without one is named and its texels left
NaN). The reference — the neutral take's reference flash — is inverted in ``six`` mode to fix
melanin; every flash (the reference flash included, so that its own Δ is exactly 0) is then
inverted in ``temporal`` mode with that melanin held (thesis §5.8: melanin does not change over a
take, so holding it removes a degree of freedom and halves the hemoglobin noise). Δhemoglobin is
the flash's hemoglobin minus the reference flash's (volume fraction), ``relative_change`` the
ratio − 1 (the robust figure across cameras: docs/science.md).

Maps are (S, S) float32, NaN where not valid; units in :data:`studio.core.images.MAP_UNITS`.
"""

from __future__ import annotations

import numpy as np

from studio.core.chromophores import invert

__all__ = ["invert_textures", "MAP_NAMES"]

MAP_NAMES = ("hemoglobin", "melanin", "specular", "diffuse", "residual", "uncertainty", "status")


def invert_textures(six: np.ndarray, contribution: np.ndarray, models: dict, mode: str = "six",
                    melanin: np.ndarray | None = None, *, noise: float | None = None, progress=None) -> dict[str, np.ndarray]:
    """Maps (name → (S, S)) of the six-primary texture ``six`` (S, S, 6); ``contribution`` (S, S)
    pair per texel (−1 invalid); ``models`` pair → SixPrimaryModel; ``melanin`` (S, S) the held
    melanin in temporal mode. Texels of a pair without a model stay NaN (status 255)."""
    shape = contribution.shape
    out = {name: np.full(shape, np.nan, np.float32) for name in MAP_NAMES}
    out["status"][:] = 255
    pairs = [int(k) for k in np.unique(contribution) if k >= 0]
    kw = {} if noise is None else {"noise": float(noise)}
    for i, k in enumerate(pairs):
        if k not in models:
            continue
        sel = contribution == k
        ref = None if mode != "temporal" else np.asarray(melanin, np.float32)[sel]
        res = invert(np.ascontiguousarray(six[sel], np.float32), models[k], mode, reference=ref, **kw,
                     progress=None if progress is None else
                     (lambda f, m, i=i: progress((i + f) / len(pairs), f"pair {k}: {m}")))
        for name in MAP_NAMES[:-1]:
            out[name][sel] = np.where(res.valid, getattr(res, name), np.nan)
        out["status"][sel] = res.status
    return out


def delta_maps(maps: dict[str, np.ndarray], reference_hemoglobin: np.ndarray) -> dict[str, np.ndarray]:
    """``delta_hemoglobin`` and ``relative_change`` against the reference flash's hemoglobin."""
    h, h0 = maps["hemoglobin"], np.asarray(reference_hemoglobin, np.float32)
    with np.errstate(invalid="ignore", divide="ignore"):
        return {"delta_hemoglobin": (h - h0).astype(np.float32),
                "relative_change": np.where(h0 > 0, h / h0 - 1.0, np.nan).astype(np.float32)}
