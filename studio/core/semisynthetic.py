"""Semi-synthetic validation on real skin spectra: can a blood change be tracked under specular?

Science notes §2: real measured spectra carry all the complexity no model has, but no ground
truth of a hemoglobin *change*. So take a real spectrum R0, fit the skin model to it, and impose a
known relative change k of its blood by the model's own ratio,

    R1 = R0_body · R_model(Ch·(1 + k)) / R_model(Ch)         (R0_body = R0 − fitted surface),

render both through a camera pair with independent specular (0–``specular_max``) and shading per
frame and per texel, add relative Gaussian noise, and compare the recovered relative change
k̂ = mean(Ch1)/mean(Ch0) − 1 over an ROI of texels with k. Contact spectrophotometers include the
surface reflection ("SCI"), which is why the fitted ``surface`` is removed before rendering.

The ROI is a patch of ``roi`` texels sharing one spectrum (independent noise, shading, specular):
it is what an artist's ROI statistic in the inspector measures; ``roi=1`` is a single texel.
Relative change is compared (not ΔCh in volume fraction) because the lookup surfaces hold the
skin's other parameters at population values, which rescales Ch per spectrum while leaving the
ratio nearly intact (science notes §2: model Cm/Ch "mean little" in absolute terms).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from studio.core.chromophores import invert
from studio.core.primaries import SixPrimaryModel
from studio.core.skin import SkinFit, fit_reflectance

__all__ = ["ChangeResult", "impose_blood_change", "track_blood_change"]


@dataclass
class ChangeResult:
    """Median relative error |k̂ − k|/k over spectra, per mode, and the per-spectrum estimates."""

    change: float
    roi: int
    noise: float
    specular_max: float
    median_error: dict[str, float]
    estimates: dict[str, np.ndarray]


def impose_blood_change(spectra: np.ndarray, change: float, fit: SkinFit | None = None):
    """Body reflectance of real spectra before and after multiplying their blood by (1 + change).

    Returns (R0_body (N, 33), R1_body (N, 33), fit) for the spectra that fitted (valid).
    """
    fit = fit or fit_reflectance(spectra)
    from studio.core.skin import default_model

    ok = fit.valid
    params = {k: v[ok] for k, v in fit.params.items()}
    body = dict(params, surface=np.zeros(int(ok.sum())))
    after = dict(body, hemoglobin=params["hemoglobin"] * (1.0 + change))
    skin = default_model()
    ratio = skin.reflectance(**after) / skin.reflectance(**body)
    r0 = np.clip(spectra[ok] - params["surface"][:, None], 1e-4, None)
    return r0, r0 * ratio, fit


def track_blood_change(spectra: np.ndarray, model: SixPrimaryModel, change: float = 0.5, *,
                       roi: int = 25, noise: float = 0.005, specular_max: float = 0.2,
                       diffuse_range=(0.7, 1.0), seed: int = 0, fit: SkinFit | None = None) -> ChangeResult:
    """Run the semi-synthetic protocol (module docstring) and score temporal, six and three modes.

    noise: relative per-channel noise (0.005 = 0.5 % of the value). The inversions are told the
    matching absolute noise (noise × 0.3, a typical skin channel value) for their uncertainties.
    """
    rng = np.random.default_rng(seed)
    r0, r1, fit = impose_blood_change(spectra, change, fit)
    n = r0.shape[0]

    def frame(refl):
        ws = rng.uniform(0.0, specular_max, (n, roi))
        wd = rng.uniform(*diffuse_range, (n, roi))
        px = wd[..., None] * model.project(refl)[:, None, :] + ws[..., None]
        return px * (1.0 + noise * rng.standard_normal(px.shape))

    f0, f1 = frame(r0), frame(r1)
    sigma = max(noise * 0.3, 1e-6)
    ref = invert(f0, model, "six", noise=sigma)
    estimates = {}
    # temporal: both frames solved with the reference's melanin, so its error is common to both
    t0 = invert(f0, model, "temporal", reference=ref, noise=sigma)
    t1 = invert(f1, model, "temporal", reference=ref, noise=sigma)
    estimates["temporal"] = _roi_change(t0.hemoglobin, t1.hemoglobin)
    estimates["six"] = _roi_change(ref.hemoglobin, invert(f1, model, "six", noise=sigma).hemoglobin)
    estimates["three"] = _roi_change(invert(f0, model, "three", noise=sigma).hemoglobin,
                                     invert(f1, model, "three", noise=sigma).hemoglobin)
    errors = {k: float(np.nanmedian(np.abs(v - change) / abs(change))) for k, v in estimates.items()}
    return ChangeResult(change, roi, noise, specular_max, errors, estimates)


def _roi_change(before: np.ndarray, after: np.ndarray) -> np.ndarray:
    """k̂ = mean(after)/mean(before) − 1 per ROI (rows), NaN texels ignored."""
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.nanmean(after, axis=1) / np.nanmean(before, axis=1) - 1.0
