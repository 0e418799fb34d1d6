"""Filter advisor: which colour filter on the second camera of a pair best reveals hemoglobin?

Thesis §6 chose its filter for "the most shifted primaries" and enough light for stereo. This
module makes both criteria quantitative for given camera responses, light and skin:

* **Expected hemoglobin error** — the Cramér-Rao lower bound (Kay 1993, *Fundamentals of
  Statistical Signal Processing*, §3.7): with per-channel Gaussian pixel noise σ_c (a fraction
  ``noise`` of the pixel value: 0.5 % by default), the Fisher
  information of the unknowns θ = (Cm, Ch, w_d, w_s) is F = Jᵀ diag(σ_c⁻²) J, J = ∂I/∂θ from the
  six-primary model, and no unbiased estimator does better than σ(Ch) = √(F⁻¹)_ChCh. Reported
  relative to Ch, as the median over the skin samples, for ``six`` (specular free) and
  ``temporal`` (melanin known) inversions; the RGB-only ``three`` bound (w_s = 0 assumed) is the
  reference a cross-polarised rig would have.
* **Light transmittance** — the filter's throughput per filtered channel, Σ S_c T L / Σ S_c L.
  With the exposure shared by the pair (stereo needs both images), a filtered channel collects
  fewer photons: shot-noise-limited noise in white-balanced units grows as σ_c = σ/√t_c. The bound
  uses this noise, so a dark filter pays for its light loss in the same figure; filters under
  ``min_transmittance`` (default 0.25: the polariser-like light loss the thesis found broke stereo,
  §3.2.2) are flagged.
* **Measured on real skin** — a bound assumes the model is exact; real skin is not the model.
  Given real reflectance spectra, each filter is also scored by the semi-synthetic protocol of
  :mod:`studio.core.semisynthetic` (a +50 % blood change tracked in temporal mode under specular
  0-0.2 and the same noise, 3×3-texel ROIs), and ranked by that error. On the Xiao 2016 spectra
  this ranking differs from the bound's: short-pass 600 nm has the best temporal bound but fails on
  real skin (its melanin reference is poorly conditioned), band-pass 500-600 nm is best.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from studio.core.primaries import SixPrimaryModel
from studio.core.skin import PARAM_NAMES, SkinModel, default_model

__all__ = ["FilterScore", "rank_filters", "default_skin_samples", "hemoglobin_crb", "predicted_roi_error"]


@dataclass
class FilterScore:
    """One filter's figures. Errors are median σ(Ch)/Ch over the skin samples (fractions)."""

    name: str
    hb_error_six: float
    hb_error_temporal: float
    transmittance: float  # mean over the three filtered channels
    channel_transmittance: tuple[float, float, float]
    too_dark: bool
    change_error: float | None = None  # semi-synthetic median |k̂ − k|/k on real spectra, if given
    rank: int = 0
    #: predicted median |k̂ − k|/k of a +50 % blood change on a 25-texel ROI with the joint
    #: estimator (:func:`predicted_roi_error`: bound averaged over the ROI + mismatch floor)
    roi_error_25: float | None = None

    def as_dict(self) -> dict:
        return asdict(self)


def default_skin_samples() -> dict[str, np.ndarray]:
    """A grid of skin types when no measured spectra are given: melanin 2-20 %, blood 0.3-2.5 %
    (volume fractions; the 5-95 % range of the Xiao 2016 fits is 2-7 % melanin, 0.2-1.8 % blood)."""
    mel, hb = np.meshgrid([0.02, 0.04, 0.08, 0.15, 0.25], [0.003, 0.006, 0.012, 0.025], indexing="ij")
    return {"melanin": mel.ravel(), "hemoglobin": hb.ravel()}


def hemoglobin_crb(model: SixPrimaryModel, skin_params: dict[str, np.ndarray], noise=0.005,
                   channel_noise_scale=None, diffuse: float = 1.0, specular: float = 0.05,
                   unknowns: str = "six") -> np.ndarray:
    """Cramér-Rao bound of σ(Ch)/Ch (N,) for skin samples under a camera-pair model.

    skin_params: arrays (N,) of skin parameters (melanin and hemoglobin at least; others default).
    noise: σ per channel as a fraction of the pixel value (relative noise, e.g. 0.005 = 0.5 %);
    channel_noise_scale (6,) multiplies it per channel.
    unknowns: "six" (Cm, Ch, w_d, w_s from 6 channels), "temporal" (Ch, w_d, w_s; Cm known) or
    "three" (Cm, Ch, w_d from RGB; w_s = 0 known).
    """
    params = {k: np.asarray(v, float) for k, v in skin_params.items() if k != "surface"}
    params = {**model.skin_params, **params}
    refl, jac = model.skin.reflectance_and_jacobian(**params)  # (N, 33), (N, 33, 9)
    im, ih = PARAM_NAMES.index("melanin"), PARAM_NAMES.index("hemoglobin")
    proj = model.projection  # (33, 6)
    d_m = diffuse * jac[..., im] @ proj
    d_h = diffuse * jac[..., ih] @ proj
    d_wd = refl @ proj
    d_ws = np.ones_like(d_wd)
    pixel = diffuse * d_wd + specular
    scale = np.ones(6) if channel_noise_scale is None else np.asarray(channel_noise_scale, float)
    sigma = float(noise) * pixel * scale[None, :]  # (N, 6)
    if unknowns == "six":
        cols, chans, k = [d_m, d_h, d_wd, d_ws], slice(0, 6), 1
    elif unknowns == "temporal":
        cols, chans, k = [d_h, d_wd, d_ws], slice(0, 6), 0
    elif unknowns == "three":
        cols, chans, k = [d_m, d_h, d_wd], slice(0, 3), 1
    else:
        raise ValueError(f"unknowns must be six, temporal or three, got {unknowns!r}")
    jm = np.stack(cols, axis=-1)[:, chans, :] / sigma[:, chans, None]  # (N, C, P)
    fisher = np.einsum("ncp,ncq->npq", jm, jm)
    # a singular Fisher matrix means Ch is not identifiable at all: infinite bound
    with np.errstate(all="ignore"):
        try:
            cov = np.linalg.inv(fisher)
            var = cov[:, k, k]
        except np.linalg.LinAlgError:
            var = np.array([np.linalg.pinv(f)[k, k] if np.linalg.matrix_rank(f) == f.shape[0] else np.inf
                            for f in fisher])
    var = np.where(var > 0, var, np.inf)
    return np.sqrt(var) / np.asarray(params["hemoglobin"], float)


def rank_filters(clear_response, illuminant, filters: dict[str, np.ndarray],
                 skin_params: dict[str, np.ndarray] | None = None, *, spectra=None,
                 noise: float = 0.005, specular: float = 0.05, shot_noise: bool = True,
                 min_transmittance: float = 0.25, skin: SkinModel | None = None,
                 progress=None) -> tuple[list[FilterScore], dict[str, float]]:
    """Rank filters (name → transmittance (33,)), best first.

    Without ``spectra`` the key is the six-mode hemoglobin bound over ``skin_params`` (default:
    :func:`default_skin_samples`); with real reflectance ``spectra`` (N, 33) the bounds use their
    fitted parameters and the key is the semi-synthetic change error measured on them. Filters
    too dark for stereo always rank last. ``progress(fraction, message)`` is called per filter.
    Returns (scores, reference) where reference holds the RGB-only ``three`` bound and the
    six-channel bound with no filter (a duplicated clear camera), for context.
    """
    skin = skin or default_model()
    fit = None
    if spectra is not None:
        from studio.core.skin import fit_reflectance

        fit = fit_reflectance(spectra)
        ok = fit.valid
        skin_params = {k: v[ok] for k, v in fit.params.items() if k != "surface"}
    samples = skin_params or default_skin_samples()
    clear = np.asarray(clear_response, float)
    light = np.asarray(illuminant, float)
    base = clear * light[:, None]
    scores = []
    for name, trans in filters.items():
        t = np.asarray(trans, float)
        model = SixPrimaryModel(clear, clear * t[:, None], light, skin, lut_size=(2, 2), name=name)
        ct = (base * t[:, None]).sum(axis=0) / base.sum(axis=0)
        scale = np.concatenate([np.ones(3), 1.0 / np.sqrt(np.maximum(ct, 1e-6))]) if shot_noise else None
        e6 = hemoglobin_crb(model, samples, noise, scale, specular=specular, unknowns="six")
        et = hemoglobin_crb(model, samples, noise, scale, specular=specular, unknowns="temporal")
        change = None
        if fit is not None:
            from studio.core.semisynthetic import track_blood_change

            full = SixPrimaryModel(clear, clear * t[:, None], light, skin, name=name)
            change = track_blood_change(spectra, full, 0.5, roi=9, noise=noise, fit=fit).median_error["temporal"]
        roi25 = predicted_roi_error(model, samples, texels=25, noise=noise, channel_noise_scale=scale)
        scores.append(FilterScore(name, float(np.median(e6)), float(np.median(et)), float(ct.mean()),
                                  tuple(float(x) for x in ct), bool(ct.mean() < min_transmittance), change,
                                  roi_error_25=roi25))
        if progress is not None:
            progress(len(scores) / len(filters), f"scored {name}")
    if fit is not None:
        scores.sort(key=lambda s: (s.too_dark, s.change_error))
    else:
        scores.sort(key=lambda s: (s.too_dark, s.hb_error_six))
    for i, s in enumerate(scores, 1):
        s.rank = i
    plain = SixPrimaryModel(clear, clear, light, skin, lut_size=(2, 2))
    reference = {"three_rgb_no_specular": float(np.median(hemoglobin_crb(plain, samples, noise, unknowns="three"))),
                 "six_without_filter": float(np.median(hemoglobin_crb(plain, samples, noise, unknowns="six")))}
    return scores, reference


def _reduced_fisher(model: SixPrimaryModel, params: dict, noise: float, channel_noise_scale,
                    diffuse: float, specular: float) -> np.ndarray:
    """Per-texel Fisher information of (Cm, Ch) (N, 2, 2) with w_d and w_s free (eliminated by
    the Schur complement), six channels, relative noise ``noise`` (as :func:`hemoglobin_crb`)."""
    params = {**model.skin_params, **{k: np.asarray(v, float) for k, v in params.items() if k != "surface"}}
    refl, jac = model.skin.reflectance_and_jacobian(**params)
    im, ih = PARAM_NAMES.index("melanin"), PARAM_NAMES.index("hemoglobin")
    proj = model.projection
    d_wd = refl @ proj
    cols = [diffuse * jac[..., im] @ proj, diffuse * jac[..., ih] @ proj, d_wd, np.ones_like(d_wd)]
    scale = np.ones(6) if channel_noise_scale is None else np.asarray(channel_noise_scale, float)
    sigma = float(noise) * (diffuse * d_wd + specular) * scale[None, :]
    j = np.stack(cols, axis=-1) / sigma[..., None]  # (N, 6, 4)
    f = np.einsum("ncp,ncq->npq", j, j)
    with np.errstate(all="ignore"):
        return f[:, :2, :2] - f[:, :2, 2:] @ np.linalg.pinv(f[:, 2:, 2:]) @ f[:, 2:, :2]


def predicted_roi_error(model: SixPrimaryModel, skin_params: dict[str, np.ndarray] | None = None, *,
                        texels: int = 25, noise: float = 0.005, change: float = 0.5,
                        specular: float = 0.1, diffuse: float = 0.85, channel_noise_scale=None,
                        mismatch_floor: float | None = None) -> float:
    """The median relative error |k̂ − k|/k a user will see tracking a blood change k on an ROI of
    ``texels`` texels with the joint ROI estimator (:mod:`studio.core.roi_estimate`).

    Statistical part: the Cramér-Rao bound of the joint problem itself — one melanin shared by
    both frames, one hemoglobin per frame, per-texel w_d and w_s — so the melanin's own
    uncertainty (large with filters that duplicate the clear channels) is counted, not assumed
    known: per frame the reduced per-texel Fisher matrix of (Cm, Ch) (:func:`_reduced_fisher`),
    ×N texels, frames joined through the shared Cm, σ_k by the delta method on k = Ch₁/Ch₀ − 1.
    Plus the model-mismatch floor (a fraction of k, calibrated on real skin) in quadrature; the
    median of |N(0, σ)| is 0.6745σ, taken over the skin samples (default:
    :func:`default_skin_samples`). ``specular``, ``diffuse``: the protocol's mean weights.
    """
    from studio.core.roi_estimate import MISMATCH_FLOOR

    floor = MISMATCH_FLOOR if mismatch_floor is None else float(mismatch_floor)
    samples = dict(skin_params or default_skin_samples())
    hb = np.asarray(samples["hemoglobin"], float)
    after = dict(samples, hemoglobin=hb * (1.0 + change))
    f0 = _reduced_fisher(model, samples, noise, channel_noise_scale, diffuse, specular)
    f1 = _reduced_fisher(model, after, noise, channel_noise_scale, diffuse, specular)
    n = hb.size
    joint = np.zeros((n, 3, 3))  # (Cm, Ch0, Ch1)
    joint[:, 0, 0] = f0[:, 0, 0] + f1[:, 0, 0]
    joint[:, 0, 1] = joint[:, 1, 0] = f0[:, 0, 1]
    joint[:, 0, 2] = joint[:, 2, 0] = f1[:, 0, 1]
    joint[:, 1, 1] = f0[:, 1, 1]
    joint[:, 2, 2] = f1[:, 1, 1]
    joint *= max(int(texels), 1)
    g = np.stack([np.zeros(n), -(1.0 + change) / hb, 1.0 / hb], axis=1)  # ∂k/∂(Cm, Ch0, Ch1)
    with np.errstate(all="ignore"):
        var = np.einsum("np,npq,nq->n", g, np.linalg.pinv(joint), g)
    stat = np.sqrt(np.where(var > 0, var, np.inf))
    total = np.sqrt(stat ** 2 + (floor * change) ** 2)
    return float(0.6745 * np.median(total) / abs(change))
