"""The camcorder's tone curve without RAW, fitted on chart patches, and the joint calibration.

**Convention.** The studio's pixels are linear and white-balanced: a perfect white diffuser reads 1
in every channel (:mod:`studio.core.primaries`). A camcorder records code values v ∈ [0, 1] of its
own linear signal x = k_c·ρ_c, where ρ_c is the pixel-convention value and k_c the channel's gain
(exposure × white balance) — :mod:`studio.synth.cameras` models exactly this. From codes alone, k_c
and the curve are confounded (only v as a function of ρ is observable); the chart's neutral
patches fix the scale, because a spectrally flat patch of reflectance a reads ρ_c = a in every
channel whatever the camera's response. A fitted channel is therefore stored as a
:class:`studio.core.transfer.ToneCurve` on the camera's linear axis x ∈ [0, 1] plus the gain
k_c, so that ``ρ = curve.decode(v) / k_c``; k_c is the parametric model's estimate of where the
camera clips (x = 1) — outside the chart's range of values nothing else constrains it.

**Models** (per channel, the better one on held-out patches is kept):

* ``"gamma"`` — a generalised BT.709 OETF (ITU-R BT.709-6 §1.2; the "offset gamma" family of
  Poynton, *Digital Video and HD*, 2nd ed., ch. 27): v = p + (1 − p)·E(kρ) with
  E(x) = (1 + b)·x^γ − b above the point where the straight line through the origin touches it,
  and that line below (so E is C¹); pedestal p, gain k, exponent γ, offset b; optionally a
  highlight knee (exponential compression above a code v_k), fitted only when the chart reaches
  codes above 0.8.
* ``"monotone"`` — a cubic B-spline in ρ with non-decreasing coefficients, which makes the curve
  monotone (de Boor, *A Practical Guide to Splines*, ch. XI), fitted by bounded least squares
  with a second-difference penalty on the coefficients (P-splines, Eilers & Marx 1996). Above the
  brightest patch it continues with the gamma model's shape, scaled to stay continuous.

**Joint solve** (:func:`calibrate_camera_response`). Neutral patches give the first linear targets
(their reflectance, from their radiance relative to the white diffuser's); a gamma fit to them
linearises every patch; the response is estimated (:func:`studio.core.radiometric.estimate_response`)
and scaled so that the white diffuser reads 1; its predictions of *all* patches — coloured ones
included — become the new targets of the tone fit, and so on. Each step lowers the same objective
(linear-domain misfit of decoded codes to radiance·response, with the scale pinned by white·r = 1),
so the alternation settles in a few rounds.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.interpolate import BSpline
from scipy.optimize import least_squares, lsq_linear

from studio.core.radiometric import ResponseEstimate, estimate_response
from studio.core.spectra import check_spectral
from studio.core.transfer import ToneCurve

__all__ = ["ChannelTone", "ToneFit", "fit_tone_channel", "fit_tone", "gamma_encode", "neutral_mask",
           "CameraResponseCalibration", "calibrate_camera_response", "TONE_MODELS"]

TONE_MODELS = ("auto", "gamma", "monotone")
TABLE_SIZE = 1024          # samples of a fitted ToneCurve table on camera-linear [0, 1]
KNEE_MIN_CODE = 0.8        # the knee is fitted only when the chart reaches codes above this
SPLINE_SMOOTHING = 1e-4    # roughness weight of the monotone spline (per sample, code² units)


# ---------------------------------------------------------------- parametric (generalised BT.709)


def _oetf(x: np.ndarray, gamma: float, b: float) -> np.ndarray:
    """E(x) = (1 + b)x^γ − b, with a linear toe through the origin tangent to it (C¹)."""
    x = np.clip(x, 0.0, 1.0)
    if b <= 0:
        return np.power(x, gamma)
    # tangency of s·x with (1 + b)x^γ − b: x0^γ = b / ((1 + b)(1 − γ))
    x0 = (b / ((1.0 + b) * (1.0 - gamma))) ** (1.0 / gamma)
    slope = (1.0 + b) * gamma * x0 ** (gamma - 1.0)
    return np.where(x < x0, slope * x, (1.0 + b) * np.power(np.maximum(x, x0), gamma) - b)


def _knee(e: np.ndarray, v_k: float, h: float) -> np.ndarray:
    """Exponential highlight compression above ``v_k``: continuous, reaches 1 at e = 1."""
    if h <= 0 or v_k >= 1:
        return e
    span = 1.0 - v_k
    over = np.maximum(e - v_k, 0.0)
    return np.where(e > v_k, v_k + span * (1.0 - np.exp(-h * over / span)) / (1.0 - np.exp(-h)), e)


def gamma_encode(rho, params: dict) -> np.ndarray:
    """Code values of pixel-convention linear values ``rho`` under the gamma model's ``params``
    (keys pedestal, gain, gamma, offset, knee, knee_strength)."""
    p = params
    e = _oetf(p["gain"] * np.asarray(rho, dtype=float), p["gamma"], p["offset"])
    e = _knee(e, p.get("knee", 1.0), p.get("knee_strength", 0.0))
    return p["pedestal"] + (1.0 - p["pedestal"]) * e


def _fit_gamma(rho: np.ndarray, code: np.ndarray, knee: bool, start: dict | None = None) -> dict:
    names = ["pedestal", "log_gain", "gamma", "offset"] + (["knee", "knee_strength"] if knee else [])
    # start at BT.709 with the gain that puts the brightest sample at its code (pedestal ignored)
    j = int(np.argmax(rho))
    k0 = np.clip(((code[j] + 0.099) / 1.099) ** (1 / 0.45) / max(rho[j], 1e-6), 0.06, 19.0)
    x0 = [min(max(code.min() * 0.3, 0.0), 0.29), np.log(k0), 0.45, 0.099]
    lo, hi = [0.0, np.log(0.05), 0.2, 0.0], [0.3, np.log(20.0), 1.0, 0.5]
    if knee:
        x0 += [0.85, 1.0]
        lo += [0.5, 0.0]
        hi += [0.999, 5.0]
    if start is not None and ("knee" in start) == knee:
        # warm start from a previous fit of nearly the same data (the joint solve's rounds): the
        # same optimum in a fraction of the iterations
        warm = [np.log(start["gain"]) if n == "log_gain" else start[n] for n in names]
        x0 = [float(np.clip(w, a, b)) for w, a, b in zip(warm, lo, hi)]

    def params(u):
        d = dict(zip(names, u, strict=True))
        d["gain"] = float(np.exp(d.pop("log_gain")))
        return d

    res = least_squares(lambda u: gamma_encode(rho, params(u)) - code, x0, bounds=(lo, hi), x_scale="jac")
    return {k: float(v) for k, v in params(res.x).items()}


# ---------------------------------------------------------------- monotone spline


def _spline_basis(rho: np.ndarray, top: float, n_coef: int) -> tuple[np.ndarray, np.ndarray]:
    """Cubic B-spline design matrix (N, n_coef) on [0, top] (clamped, uniform knots) and knots."""
    inner = np.linspace(0.0, top, n_coef - 2)
    knots = np.concatenate([[0.0] * 3, inner, [top] * 3])
    x = np.clip(rho, 0.0, top)
    return BSpline.design_matrix(x, knots, 3).toarray(), knots


def _fit_monotone(rho: np.ndarray, code: np.ndarray, top: float, gamma_params: dict,
                  smoothing: float = SPLINE_SMOOTHING) -> dict:
    """Monotone cubic B-spline of code on ρ; the roughness penalty acts on its deviation from the
    gamma fit (``gamma_params``), so where samples are few — the chart's ends — it follows the
    parametric shape instead of bending freely (the parametric model spans the penalty's null space)."""
    n_coef = int(np.clip(len(rho) // 4, 5, 10))
    b, knots = _spline_basis(rho, top, n_coef)
    dense = np.linspace(0.0, top, 8 * n_coef)
    c_gamma = np.linalg.lstsq(_spline_basis(dense, top, n_coef)[0], gamma_encode(dense, gamma_params), rcond=None)[0]
    lower = np.tril(np.ones((n_coef, n_coef)))          # c = L z, z = (c0, δ1 … δn), δ ≥ 0
    d2 = np.diff(np.eye(n_coef), 2, axis=0)
    root = np.sqrt(smoothing * len(rho))
    a = np.vstack([b @ lower, root * d2 @ lower])
    y = np.concatenate([code, root * d2 @ c_gamma])
    z = lsq_linear(a, y, bounds=(np.r_[0.0, np.zeros(n_coef - 1)], np.r_[1.0, np.full(n_coef - 1, np.inf)])).x
    return {"knots": knots.tolist(), "coef": (lower @ z).tolist(), "top": float(top)}


def _monotone_encode(rho, spline: dict, gamma_params: dict) -> np.ndarray:
    rho = np.asarray(rho, dtype=float)
    top = spline["top"]
    s = BSpline(np.asarray(spline["knots"]), np.asarray(spline["coef"]), 3, extrapolate=False)
    inside = s(np.clip(rho, 0.0, top))
    v_top = float(s(top))
    g_top = float(gamma_encode(top, gamma_params))
    scale = (1.0 - v_top) / max(1.0 - g_top, 1e-6)
    above = v_top + (gamma_encode(rho, gamma_params) - g_top) * scale
    return np.where(rho <= top, inside, above)


# ---------------------------------------------------------------- one channel


@dataclass(frozen=True)
class ChannelTone:
    """One channel's fitted tone curve: ``curve`` on camera-linear [0, 1] and the ``gain`` k.

    Pixel-convention value ρ = ``curve.decode(v) / gain``; ``code_range`` is the span of codes
    the fit saw (outside it the curve is extrapolated); ``heldout_rms`` the held-out linear RMS of
    each model tried (pixel-convention units).
    """

    curve: ToneCurve
    gain: float
    model: str
    params: dict
    code_range: tuple[float, float]
    heldout_rms: dict = field(default_factory=dict)

    def decode(self, code) -> np.ndarray:
        return self.curve.decode(code) / self.gain

    def encode(self, rho) -> np.ndarray:
        return self.curve.encode(np.asarray(rho) * self.gain)

    def to_dict(self) -> dict:
        return {"curve": self.curve.to_dict(), "gain": self.gain, "model": self.model,
                "params": self.params, "code_range": list(self.code_range), "heldout_rms": self.heldout_rms}

    @classmethod
    def from_dict(cls, d: dict) -> "ChannelTone":
        return cls(ToneCurve.from_dict(d["curve"]), float(d["gain"]), d["model"], d.get("params", {}),
                   tuple(d.get("code_range", (0.0, 1.0))), d.get("heldout_rms", {}))


def _tabulate(encode_rho, gain: float, name: str) -> ToneCurve:
    x = np.linspace(0.0, 1.0, TABLE_SIZE)
    codes = np.clip(encode_rho(x / gain), 0.0, 1.0)
    codes = np.maximum.accumulate(codes) + np.linspace(0.0, 1e-6, TABLE_SIZE)  # strictly increasing
    return ToneCurve.from_table(np.clip(codes / max(codes[-1], 1.0), 0.0, 1.0), name)


def _folds(n: int, k: int, order: np.ndarray) -> np.ndarray:
    fold = np.empty(n, dtype=int)
    fold[order] = np.arange(n) % k     # interleaved along the sorted targets: every fold spans the range
    return fold


def fit_tone_channel(code, rho, *, model: str = "auto", knee: bool | None = None, folds: int = 5,
                     start: ChannelTone | None = None) -> ChannelTone:
    """Fit one channel's code → pixel-value curve from samples (codes (N,), targets ρ (N,)).

    ``model``: "gamma", "monotone" or "auto" (the lower held-out linear RMS over ``folds``
    interleaved folds, the flexible model only if better by two standard errors;
    the monotone model needs ≥ 12 samples). ``knee``: fit the gamma model's
    highlight knee (default: only if codes above :data:`KNEE_MIN_CODE` were seen). ``start``: a
    previous fit of similar data whose gamma parameters start the final fit (joint-solve rounds).
    """
    if model not in TONE_MODELS:
        raise ValueError(f"unknown tone model {model!r}; known: {', '.join(TONE_MODELS)}")
    v = np.asarray(code, dtype=float).ravel()
    r = np.asarray(rho, dtype=float).ravel()
    ok = np.isfinite(v) & np.isfinite(r)
    v, r = v[ok], r[ok]
    if v.size < 4:
        raise ValueError(f"a tone curve needs at least 4 patches with codes, got {v.size}")
    knee = bool(v.max() > KNEE_MIN_CODE) if knee is None else knee
    top = float(r.max()) * 1.02
    candidates = ["gamma", "monotone"] if model == "auto" else [model]
    if v.size < 12 and "monotone" in candidates:
        if model == "monotone":
            raise ValueError("the monotone tone model needs at least 12 patches")
        candidates = ["gamma"]

    gamma_fits: dict = {}

    def fit(m, vv, rr, key):
        if key not in gamma_fits:  # the monotone model extrapolates with the gamma fit of the same data
            warm = start.params.get("gamma") if (start is not None and key == "all") else None
            gamma_fits[key] = _fit_gamma(rr, vv, knee, warm)
        g = gamma_fits[key]
        return (g, None) if m == "gamma" else (g, _fit_monotone(rr, vv, top, g))

    def decode_fn(m, g, s):
        enc = (lambda x: gamma_encode(x, g)) if m == "gamma" else (lambda x: _monotone_encode(x, s, g))
        return _tabulate(enc, g["gain"], m), g["gain"]

    heldout, errors = {}, {}
    k = int(min(folds, v.size)) if folds else 0
    if k >= 2:
        fold = _folds(v.size, k, np.argsort(r))
        for m in candidates:
            err = np.empty(v.size)
            for f in range(k):
                tr, te = fold != f, fold == f
                g, s = fit(m, v[tr], r[tr], f)
                curve, gain = decode_fn(m, g, s)
                err[te] = curve.decode(v[te]) / gain - r[te]
            errors[m] = err ** 2
            heldout[m] = float(np.sqrt(np.mean(err ** 2)))
    best = "gamma" if "gamma" in candidates else candidates[0]
    if "monotone" in errors and "gamma" in errors:
        # the flexible model must beat the parametric one clearly: by two standard errors of the
        # paired per-patch difference (a one-sided test at ≈ 2 %; a stricter form of the
        # one-standard-error rule, Hastie, Tibshirani & Friedman, ESL 2nd ed. §7.10). With one
        # standard error the spline won on noise on a rig camera and was 1.9 % off at the chart's top.
        d = errors["gamma"] - errors["monotone"]
        if d.mean() > 2.0 * d.std(ddof=1) / np.sqrt(d.size):
            best = "monotone"
    g, s = fit(best, v, r, "all")
    curve, gain = decode_fn(best, g, s)
    params = {"gamma": g} | ({"spline": s} if s is not None else {})
    return ChannelTone(curve, float(gain), best, params, (float(v.min()), float(v.max())), heldout)


@dataclass(frozen=True)
class ToneFit:
    """A camera's three fitted channels (R, G, B); ``decode``/``encode`` act on (..., 3) arrays."""

    channels: tuple[ChannelTone, ChannelTone, ChannelTone]

    def decode(self, codes) -> np.ndarray:
        """Pixel-convention linear values (..., 3) of code values (..., 3) in [0, 1]."""
        v = np.asarray(codes, dtype=float)
        return np.stack([ch.decode(v[..., c]) for c, ch in enumerate(self.channels)], axis=-1)

    def encode(self, rho) -> np.ndarray:
        """Code values (..., 3) of pixel-convention linear values (..., 3) (the inverse)."""
        x = np.asarray(rho, dtype=float)
        return np.stack([ch.encode(x[..., c]) for c, ch in enumerate(self.channels)], axis=-1)

    def to_dict(self) -> dict:
        return {"channels": [ch.to_dict() for ch in self.channels]}

    @classmethod
    def from_dict(cls, d: dict) -> "ToneFit":
        return cls(tuple(ChannelTone.from_dict(c) for c in d["channels"]))


def fit_tone(codes, targets, *, model: str = "auto", start: ToneFit | None = None, **options) -> ToneFit:
    """Fit all three channels: codes (N, 3) in [0, 1] against pixel-convention targets (N, 3);
    ``start``: a previous fit to warm-start from."""
    v = np.asarray(codes, dtype=float)
    t = np.asarray(targets, dtype=float)
    if v.ndim != 2 or v.shape[1] != 3 or t.shape != v.shape:
        raise ValueError(f"codes and targets must both be (N, 3); got {v.shape} and {t.shape}")
    return ToneFit(tuple(fit_tone_channel(v[:, c], t[:, c], model=model, start=None if start is None
                                          else start.channels[c], **options) for c in range(3)))


# ---------------------------------------------------------------- joint calibration


@dataclass
class CameraResponseCalibration:
    """Result of :func:`calibrate_camera_response`.

    ``response.curves`` (33, 3) are scaled so that the white diffuser reads 1 (pixel convention);
    ``linear`` (J, 3) are the patches' decoded codes, ``targets`` (J, 3) radiance @ curves.
    """

    response: ResponseEstimate
    tone: ToneFit
    linear: np.ndarray
    targets: np.ndarray
    iterations: int
    history: list


def neutral_mask(reflectance, max_flatness: float = 0.05) -> np.ndarray:
    """(J,) bool: patches whose reflectance (J, 33) is spectrally flat — standard deviation over the
    bands below ``max_flatness`` × its mean — so that they read their reflectance in every channel
    whatever the camera's response. On the ColorChecker 24 (Ohta spectra) the greys from neutral
    6.5 to black are 0.026–0.037, while white (0.10) and neutral 8 (0.065) fall toward the blue and
    fail, and its colours are ≥ 0.31; on the SG-like 140 set two patches pass. The first tone fit
    only needs a few; the coloured patches take over in the joint solve."""
    refl = check_spectral(reflectance, "reflectance", axis=1)
    return refl.std(axis=1) < max_flatness * np.maximum(refl.mean(axis=1), 1e-12)


def _neutral_reflectance(radiance: np.ndarray, white: np.ndarray) -> np.ndarray:
    """Reflectance of (near-)neutral patches: least-squares ratio of their radiance to white's."""
    return radiance @ white / float(white @ white)


def calibrate_camera_response(radiance, codes, neutral, white, *, transmittance=None, tone_model: str = "auto",
                              max_iter: int = 8, tol: float = 1e-4, **response_options) -> CameraResponseCalibration:
    """Tone curves and spectral response of one camera from chart patches, without RAW.

    Parameters
    ----------
    radiance : (J, 33) patch spectral radiance (multispectral capture, relative units).
    codes : (J, 3) the camera's code values in [0, 1] (mean over frames; unusable patches left out).
    neutral : (J,) bool, the patches that are spectrally flat greys (≥ 4 of them, spanning the range).
    white : (33,) radiance of a perfect white diffuser under the chart's light, same units (e.g. a
        neutral patch's radiance divided by its known reflectance).
    transmittance : (33,) filter in front of the camera (filtered cameras are calibrated with it on).
    tone_model : "auto", "gamma" or "monotone" (:func:`fit_tone_channel`).
    max_iter, tol : alternation rounds, and the stop on the change of the linear values (pixel units).
    response_options : passed to :func:`studio.core.radiometric.estimate_response` (method, …).
    """
    a = check_spectral(radiance, "radiance", axis=1)
    v = np.asarray(codes, dtype=float)
    mask = np.asarray(neutral, dtype=bool)
    wht = check_spectral(white, "white")
    if v.shape != (a.shape[0], 3) or mask.shape != (a.shape[0],):
        raise ValueError(f"codes must be (J, 3) and neutral (J,) for J = {a.shape[0]} patches; got "
                         f"{v.shape} and {mask.shape}")
    if not np.all(np.isfinite(v)) or v.min() < 0 or v.max() > 1:
        raise ValueError("codes must be finite and within [0, 1] (leave out unusable patches)")
    if v.max() >= 254.5 / 255:
        raise ValueError("codes at 255 are clipped: leave saturated patches out (they only bound the curve)")
    if mask.sum() < 4:
        raise ValueError(f"the tone curve needs at least 4 neutral patches, got {int(mask.sum())}")
    refl = _neutral_reflectance(a[mask], wht)
    tone = fit_tone(v[mask], np.repeat(refl[:, None], 3, axis=1), model="gamma", folds=0)
    opts = {"heldout": False} | response_options
    history, lin, it = [], tone.decode(v), 0
    for it in range(1, max_iter + 1):
        est = estimate_response(a, lin, transmittance=transmittance, **opts)
        if it == 2:
            # from the third round on the weights stay fixed, so the rounds descend one fixed
            # objective and settle (re-chosen weights jump between grid points and kept the linear
            # values oscillating by ~5e-4); the final estimate chooses them again
            opts.setdefault("alpha", est.alpha)
            opts.setdefault("beta", est.beta)
        curves = est.curves / (wht @ est.curves)[None, :]      # white diffuser → 1
        targets = a @ curves
        tone = fit_tone(v, targets, model="gamma", folds=0, start=tone)
        new = tone.decode(v)
        change = float(np.max(np.abs(new - lin)))
        history.append({"iteration": it, "change": change, "alpha": est.alpha, "beta": est.beta,
                        "rms": est.rms.tolist()})
        lin = new
        if change < tol:
            break
    # final: model choice on held-out patches, then the response with its held-out predictions
    tone = fit_tone(v, targets, model=tone_model)
    lin = tone.decode(v)
    est = estimate_response(a, lin, transmittance=transmittance, **({"heldout": True} | response_options))
    # the convention exactly (the last tone fit used curves normalised the same way, so ≈ 1)
    scale = (wht @ est.curves)[None, :]
    est.curves, est.uncertainty = est.curves / scale, est.uncertainty / scale
    est.predicted, est.heldout = est.predicted / scale, est.heldout / scale
    est.residuals = lin - est.predicted
    est.rms = np.sqrt(np.mean(est.residuals ** 2, axis=0))
    est.heldout_rms = np.sqrt(np.nanmean((lin - est.heldout) ** 2, axis=0))
    return CameraResponseCalibration(est, tone, lin, a @ est.curves, it, history)
