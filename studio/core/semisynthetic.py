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

from dataclasses import dataclass, field

import numpy as np

from studio.core.chromophores import invert
from studio.core.primaries import SixPrimaryModel
from studio.core.roi_estimate import MISMATCH_FLOOR, roi_pixels, solve_roi
from studio.core.skin import SkinFit, fit_reflectance

__all__ = ["ChangeResult", "impose_blood_change", "track_blood_change", "JOINT_KEYS"]

#: The joint ROI estimators :func:`track_blood_change` scores (see its docstring)
JOINT_KEYS = ("temporal_joint", "shared_joint", "six_joint", "three_joint")


@dataclass
class ChangeResult:
    """Median relative error |k̂ − k|/k over spectra, per mode, and the per-spectrum estimates."""

    change: float
    roi: int
    noise: float
    specular_max: float
    median_error: dict[str, float]
    estimates: dict[str, np.ndarray]
    #: 1σ of the joint estimates (same keys as their estimates), with the model-mismatch floor
    sigma: dict[str, np.ndarray] = field(default_factory=dict)

    def coverage(self, key: str) -> float:
        """Fraction of spectra whose joint estimate lies within its ±1σ of the imposed change."""
        err = np.abs(self.estimates[key] - self.change)
        ok = np.isfinite(err) & np.isfinite(self.sigma[key])
        return float(np.mean(err[ok] <= self.sigma[key][ok]))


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
                       diffuse_range=(0.7, 1.0), seed: int = 0, fit: SkinFit | None = None,
                       joint: bool | tuple[str, ...] = False, per_texel: bool = True,
                       mismatch_floor: float = MISMATCH_FLOOR) -> ChangeResult:
    """Run the semi-synthetic protocol (module docstring) and score temporal, six and three modes.

    noise: relative per-channel noise (0.005 = 0.5 % of the value). The inversions are told the
    matching absolute noise (noise × 0.3, a typical skin channel value) for their uncertainties.
    per_texel: score the per-texel inversions averaged over the ROI (keys temporal, six, three).
    joint: also score the joint ROI estimators of :mod:`studio.core.roi_estimate` (one melanin
    and hemoglobin per ROI and frame, per-texel weights), with their 1σ in ``sigma``:
    ``temporal_joint`` (melanin from the reference frame's ROI, held in both frames),
    ``shared_joint`` (one melanin solved from both frames), ``six_joint`` (each frame alone),
    ``three_joint`` (RGB only); a tuple of these keys scores only those.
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
    estimates, sigmas = {}, {}
    if per_texel:
        ref = invert(f0, model, "six", noise=sigma)
        # temporal: both frames solved with the reference's melanin, so its error is common to both
        t0 = invert(f0, model, "temporal", reference=ref, noise=sigma)
        t1 = invert(f1, model, "temporal", reference=ref, noise=sigma)
        estimates["temporal"] = _roi_change(t0.hemoglobin, t1.hemoglobin)
        estimates["six"] = _roi_change(ref.hemoglobin, invert(f1, model, "six", noise=sigma).hemoglobin)
        estimates["three"] = _roi_change(invert(f0, model, "three", noise=sigma).hemoglobin,
                                         invert(f1, model, "three", noise=sigma).hemoglobin)
    if joint:
        keys = JOINT_KEYS if joint is True else tuple(joint)
        est = {k: np.full(n, np.nan) for k in keys}
        sig = {k: np.full(n, np.nan) for k in keys}
        # the noise-free floor is the limit of the same (noise-weighted) estimator: weight as 0.5 %
        kw = dict(noise=1e-6, relative_noise=noise if noise > 0 else 0.005, mismatch_floor=mismatch_floor)
        for j in range(n):
            a, b = roi_pixels(f0[j]), roi_pixels(f1[j])
            ref_roi = solve_roi(a, model, **kw) if {"temporal_joint", "six_joint"} & set(keys) else None
            for key in keys:
                if key == "six_joint":  # each frame alone: relative variances add, the floor once
                    after = solve_roi(b, model, **kw)
                    k_hat = after.hemoglobin[0] / ref_roi.hemoglobin[0] - 1.0
                    rel = np.hypot(ref_roi.hemoglobin_sigma[0] / ref_roi.hemoglobin[0],
                                   after.hemoglobin_sigma[0] / after.hemoglobin[0])
                    est[key][j], sig[key][j] = k_hat, np.hypot(rel * (1.0 + k_hat), mismatch_floor * k_hat)
                    continue
                if key == "temporal_joint":
                    fit_j = solve_roi([a, b], model, melanin=ref_roi.melanin,
                                      melanin_sigma=ref_roi.melanin_sigma, **kw)
                elif key == "shared_joint":
                    fit_j = solve_roi([a, b], model, **kw)
                else:
                    fit_j = solve_roi([a, b], model, mode="three", **kw)
                est[key][j], sig[key][j] = fit_j.change(1, 0)
        estimates.update(est)
        sigmas.update(sig)
    errors = {k: float(np.nanmedian(np.abs(v - change) / abs(change))) for k, v in estimates.items()}
    return ChangeResult(change, roi, noise, specular_max, errors, estimates, sigmas)


def _roi_change(before: np.ndarray, after: np.ndarray) -> np.ndarray:
    """k̂ = mean(after)/mean(before) − 1 per ROI (rows), NaN texels ignored."""
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.nanmean(after, axis=1) / np.nanmean(before, axis=1) - 1.0
