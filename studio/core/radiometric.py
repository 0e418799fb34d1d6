"""Camera spectral response from chart patches: regularised, non-negative least squares with a prior.

The model (thesis ch. 4, eq. 2): a camera's linear value of patch j in channel c is

    D_jc = Σ_i S_ij L_i R_ic = A_j · r_c,        A = radiance (J, 33), r_c = R_:,c (33,)

with ``A`` the patches' spectral radiance measured by the multispectral camera (reflectance S
times light L, on :data:`studio.core.spectra.WAVELENGTHS`, the capture's relative units) and D
*linear* camera values (the tone curve already undone, :mod:`studio.core.tone_curve`). A chart's
radiance matrix has only ≈ 9–11 useful dimensions for 33 unknowns per channel (science notes §4),
so the plain least-squares solution is dominated by noise; the estimators here add, per channel,

    ‖W(A q − y)‖² + s·(α‖D₂ q‖² + β‖Q q‖²),    q ≥ 0,   r = T ⊙ q

* ``W``: per-observation weights 1/σ (default: relative noise, σ ∝ value + floor);
* α‖D₂ q‖²: the thesis's smoothness term (§4.3 uses first differences; second differences
  are used here, as in Tikhonov–Phillips regularisation, so that a linear trend is not penalised);
* β‖Q q‖² with Q = I − P_B: the part of the response outside the span of known cameras' shapes
  (:mod:`studio.core.response_prior`, Jiang et al. 2013) — a soft prior, which the data can
  override where the camera differs from the ones measured;
* q ≥ 0: responses are non-negative (solved by NNLS on the stacked system, Lawson & Hanson 1974,
  :func:`scipy.optimize.nnls`);
* ``T``: the transmittance of a filter in front of the camera (known), so that the smoothness and
  the prior act on the camera behind it and the filter's sharp edges are not smoothed away;
* ``s = tr(AᵀWᵀWA)/33`` makes α and β dimensionless (independent of radiance units).

α (and β) are chosen on held-out patches: leave-one-out cross-validation of the unconstrained
solution, exact and cheap through the hat matrix (LOO residual e_j/(1 − H_jj); Wahba 1990,
"Spline Models for Observational Data", §4.2), summed over the three channels (per-channel choice
was unstable, science notes §4); of the grid's weights the most regularised one within one
standard error of the least LOO error is kept (:func:`_choose_weights`). The reported held-out
predictions are then honest refits with the constraint, each patch predicted by a fit that never
saw it (``folds``-fold CV).

Uncertainty (1σ per band) is the Bayesian posterior covariance of the regularised problem,
σ̂²·(AᵀWᵀWA + Ω)⁻¹, with σ̂² = RSS/(J − tr H) (Wahba 1983, "Bayesian 'confidence intervals' for
the cross-validated smoothing spline", JRSS B 45:133): unlike the sandwich covariance of the
estimator it includes the bias the regulariser allows, which is what dominates at 33 unknowns
from ≈10 effective dimensions; and unlike a bootstrap over patches it costs one 33 × 33 inverse.
It ignores the non-negativity constraint (it overstates the uncertainty where a band sits at 0).

Methods (``method=``): ``"pinv"`` — Moore–Penrose pseudo-inverse (baseline); ``"tikhonov"`` —
ridge ‖q‖², α by LOO (baseline); ``"smooth"`` — thesis smoothness + non-negativity; ``"prior"``
(default) — smoothness + non-negativity + the known-camera prior.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
from scipy.optimize import nnls

from studio.core.response_prior import ResponseBasis, response_basis
from studio.core.spectra import N_BANDS, check_spectral, resample

__all__ = ["ResponseEstimate", "estimate_response", "METHODS", "relative_full_scale_rmse",
           "chart_xyz", "reprojection_delta_e", "second_difference"]

METHODS = ("prior", "smooth", "tikhonov", "pinv")
#: Dimensionless weight grids searched by cross-validation.
ALPHA_GRID = np.logspace(-7, 1, 17)
BETA_GRID = np.logspace(-4, 2, 7)   # > 0: "prior" always uses the prior ("smooth" is β = 0)


@dataclass
class ResponseEstimate:
    """An estimated camera response and what a supervisor needs to judge it.

    Shapes: J patches, 33 bands, 3 channels (R, G, B). Units: ``curves`` in linear camera value
    per unit of the radiance's scale; ``predicted``, ``residuals``, ``heldout`` in the linear
    camera values given (``observed``).
    """

    curves: np.ndarray          # (33, 3) response r = T ⊙ q
    uncertainty: np.ndarray     # (33, 3) 1σ per band (posterior; see the module docstring)
    predicted: np.ndarray       # (J, 3) radiance @ curves
    residuals: np.ndarray       # (J, 3) observed − predicted
    heldout: np.ndarray         # (J, 3) cross-validated predictions (each patch left out of its fit)
    alpha: float                # smoothness (or ridge) weight used, dimensionless (× s)
    beta: float                 # prior weight used, dimensionless (0 unless method "prior")
    method: str
    rms: np.ndarray             # (3,) RMS of residuals per channel
    heldout_rms: np.ndarray     # (3,) RMS of observed − heldout per channel
    sigma: np.ndarray           # (3,) residual standard deviation of w·y (weights normalised to mean 1)
    dof: np.ndarray             # (3,) effective degrees of freedom tr(H) of the unconstrained fit
    cv_score: float             # summed LOO weighted squared error at the chosen weights
    details: dict = field(default_factory=dict)

    def summary(self) -> dict:
        """Scalars for reports and JSON (floats and lists only)."""
        return {"method": self.method, "alpha": float(self.alpha), "beta": float(self.beta),
                "rms": self.rms.tolist(), "heldout_rms": self.heldout_rms.tolist(),
                "sigma": self.sigma.tolist(), "dof": self.dof.tolist(), "cv_score": float(self.cv_score)}


@lru_cache(maxsize=4)
def second_difference(n: int = N_BANDS) -> np.ndarray:
    """(n − 2, n) second-difference operator D₂ (rows 1, −2, 1)."""
    d = np.zeros((n - 2, n))
    i = np.arange(n - 2)
    d[i, i], d[i, i + 1], d[i, i + 2] = 1.0, -2.0, 1.0
    d.setflags(write=False)
    return d


def _weights(observed: np.ndarray, weights) -> np.ndarray:
    """(J, 3) row weights 1/σ, normalised to mean 1 per channel."""
    if isinstance(weights, str):
        if weights == "uniform":
            w = np.ones_like(observed)
        elif weights == "relative":
            # σ ∝ value + 2 % of the channel's top value: relative patch noise, with a floor so
            # that the darkest patches (where offsets and flare dominate) do not get all the weight
            top = np.maximum(np.abs(observed).max(axis=0, keepdims=True), 1e-12)
            w = 1.0 / (np.abs(observed) + 0.02 * top)
        else:
            raise ValueError(f"weights must be 'relative', 'uniform' or an array, not {weights!r}")
    else:
        w = np.broadcast_to(np.asarray(weights, dtype=float), observed.shape).copy()
        if np.any(w < 0) or not np.all(np.isfinite(w)):
            raise ValueError("weights must be finite and non-negative")
    return w / np.maximum(w.mean(axis=0, keepdims=True), 1e-300)


def _loo(a: np.ndarray, y: np.ndarray, omega: np.ndarray):
    """Unconstrained regularised solution and its exact leave-one-out residuals.

    a (J, n) weighted design, y (J,) weighted data, omega (n, n) penalty. Returns
    (q (n,), LOO residuals (J,), residuals (J,), tr H, G = (aᵀa + Ω)⁻¹).
    """
    normal = a.T @ a + omega
    try:
        g = np.linalg.inv(normal) if np.any(omega) else np.linalg.pinv(normal, hermitian=True)
    except np.linalg.LinAlgError:
        g = np.linalg.pinv(normal, hermitian=True)
    ga = g @ a.T                                  # (n, J)
    q = ga @ y
    h = np.sum(a * ga.T, axis=1)                  # diag of the hat matrix a G aᵀ
    e = y - a @ q
    return q, e / np.maximum(1.0 - h, 1e-9), e, float(h.sum()), g


def estimate_response(radiance, observed, *, method: str = "prior", weights="relative",
                      transmittance=None, alpha: float | None = None, beta: float | None = None,
                      basis: ResponseBasis | None = None, prior_exclude=(), folds: int = 10,
                      heldout: bool = True, rule: str = "1se") -> ResponseEstimate:
    """Estimate a camera's RGB spectral response from chart patches (see the module docstring).

    Parameters
    ----------
    radiance : (J, 33) spectral radiance of the J patches on the studio's grid (relative units).
    observed : (J, 3) linear camera values of the same patches (tone curve undone).
    method : one of :data:`METHODS`; ``"prior"`` (default) is the most accurate (benchmarks).
    weights : "relative" (σ ∝ value + 2 % of the top value), "uniform", or (J, 3) / (J, 1) 1/σ.
    transmittance : (33,) filter in front of the camera (its response includes it), or None.
    alpha, beta : fixed dimensionless weights instead of the cross-validated choice.
    basis : the prior's basis; default :func:`studio.core.response_prior.response_basis` of all
        known cameras except ``prior_exclude`` (leave a camera under test out of its prior).
    folds : folds of the held-out refits that give ``heldout`` (≥ J means leave-one-out).
    rule : "1se" (default: the most regularised weights within one standard error of the least
        LOO error) or "min" (the least LOO error).
    heldout : compute the constrained held-out predictions (costs ``folds`` refits per channel);
        if False — and always for "pinv" and "tikhonov", whose closed form is then exact —
        ``heldout`` holds the unconstrained closed-form leave-one-out predictions.

    Returns a :class:`ResponseEstimate`.
    """
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}; known: {', '.join(METHODS)}")
    a0 = check_spectral(radiance, "radiance", axis=1)
    y0 = np.asarray(observed, dtype=float)
    if a0.ndim != 2 or y0.shape != (a0.shape[0], 3):
        raise ValueError(f"radiance must be (J, 33) and observed (J, 3); got {a0.shape} and {y0.shape}")
    if not (np.all(np.isfinite(a0)) and np.all(np.isfinite(y0))):
        raise ValueError("radiance and observed values must be finite (leave out unusable patches)")
    n_patch = a0.shape[0]
    if n_patch < 4:
        raise ValueError(f"a response needs at least 4 patches, got {n_patch}")
    t = np.ones(N_BANDS) if transmittance is None else check_spectral(transmittance, "transmittance")
    a_q = a0 * t[None, :]                     # design for q (the camera behind the filter)
    w = _weights(y0, weights)

    d2 = second_difference()
    smooth_pen = d2.T @ d2
    if method == "prior":
        basis = basis or response_basis(tuple(prior_exclude))
        outside = [basis.projector_complement(c) for c in range(3)]
    else:
        outside = [np.zeros((N_BANDS, N_BANDS))] * 3

    def penalty(c: int, s: float, al: float, be: float) -> np.ndarray:
        if method == "tikhonov":
            return s * al * np.eye(N_BANDS)
        if method == "pinv":
            return np.zeros((N_BANDS, N_BANDS))
        return s * (al * smooth_pen + be * outside[c])

    def penalty_root(c: int, s: float, al: float, be: float) -> np.ndarray:
        """R with RᵀR = penalty (Q is a projector, so QᵀQ = Q): rows of the stacked NNLS."""
        return np.vstack([np.sqrt(s * al) * d2, np.sqrt(s * be) * outside[c]])

    designs = [w[:, c:c + 1] * a_q for c in range(3)]
    targets = [w[:, c] * y0[:, c] for c in range(3)]
    scales = [float(np.trace(d.T @ d)) / N_BANDS for d in designs]

    # --- weights by leave-one-out CV (unconstrained part, closed form), shared by the channels
    if method == "pinv":
        grid = [(0.0, 0.0)]
    else:
        alphas = ALPHA_GRID if alpha is None else [float(alpha)]
        betas = (BETA_GRID if beta is None else [float(beta)]) if method == "prior" else [0.0]
        grid = [(al, be) for al in alphas for be in betas]
    al, be = grid[0]
    if len(grid) > 1:
        al, be = _choose_weights(grid, lambda c, al_, be_: _loo(designs[c], targets[c],
                                                                 penalty(c, scales[c], al_, be_)), rule)

    curves = np.empty((N_BANDS, 3))
    unc = np.empty((N_BANDS, 3))
    loo_pred = np.empty((n_patch, 3))
    sigma, dof = np.empty(3), np.empty(3)
    cv_score = 0.0
    constrained = method in ("smooth", "prior")
    for c in range(3):
        omega = penalty(c, scales[c], al, be)
        q, e_loo, e, tr_h, g = _loo(designs[c], targets[c], omega)
        cv_score += float(np.sum(e_loo ** 2))
        dof[c] = tr_h
        if constrained:
            q = _nnls_fit(designs[c], targets[c], penalty_root(c, scales[c], al, be))
            e = targets[c] - designs[c] @ q
        sigma[c] = np.sqrt(np.sum(e ** 2) / max(n_patch - tr_h, 1.0))
        curves[:, c] = t * q
        unc[:, c] = t * sigma[c] * np.sqrt(np.clip(np.diag(g), 0.0, None))
        with np.errstate(divide="ignore", invalid="ignore"):
            loo_pred[:, c] = np.where(w[:, c] > 0, (targets[c] - e_loo) / w[:, c], np.nan)

    predicted = a0 @ curves
    if heldout and constrained:
        held = _heldout_refits(designs, targets, a0, t, [penalty_root(c, scales[c], al, be) for c in range(3)],
                               folds)
    else:
        held = loo_pred
    residuals = y0 - predicted
    return ResponseEstimate(
        curves=curves, uncertainty=unc, predicted=predicted, residuals=residuals, heldout=held,
        alpha=float(al), beta=float(be), method=method, rms=np.sqrt(np.mean(residuals ** 2, axis=0)),
        heldout_rms=np.sqrt(np.nanmean((y0 - held) ** 2, axis=0)), sigma=sigma, dof=dof, cv_score=cv_score,
        details={"scale": scales, "grid_size": len(grid), "folds": min(folds, n_patch),
                 "weights": weights if isinstance(weights, str) else "array",
                 "filtered": transmittance is not None,
                 "prior_cameras": list(basis.cameras) if method == "prior" else []})


def _choose_weights(grid, loo, rule: str) -> tuple[float, float]:
    """The (α, β) of ``grid`` with the least leave-one-out error, or — ``rule="1se"`` — the most
    regularised one (fewest effective degrees of freedom tr H) whose LOO error exceeds the least by
    less than one standard error of that (per-patch, paired) difference: the one-standard-error
    rule (Breiman et al. 1984, CART §3.4.3; Hastie, Tibshirani & Friedman, ESL §7.10). Plain LOO
    occasionally picks a nearly unregularised fit whose error is only noise-level lower (seen:
    16 % instead of 3 % RMSE on one rig camera)."""
    per_patch, dofs = [], []
    for al, be in grid:
        err, dof = 0.0, 0.0
        for c in range(3):
            _, e_loo, _, tr_h, _ = loo(c, al, be)
            err, dof = err + e_loo ** 2, dof + tr_h
        per_patch.append(err)
        dofs.append(dof)
    scores = [float(e.sum()) for e in per_patch]
    i = int(np.argmin(scores))
    if rule == "1se":
        def within(k):
            d = per_patch[k] - per_patch[i]
            return d.sum() <= d.std(ddof=1) * np.sqrt(d.size)
        i = min((k for k in range(len(grid)) if within(k)), key=lambda k: dofs[k])
    elif rule != "min":
        raise ValueError(f"rule must be '1se' or 'min', not {rule!r}")
    return grid[i]


def _nnls_fit(a: np.ndarray, y: np.ndarray, root: np.ndarray) -> np.ndarray:
    """argmin ‖a q − y‖² + ‖root q‖² subject to q ≥ 0 (NNLS on the stacked system)."""
    q, _ = nnls(np.vstack([a, root]), np.concatenate([y, np.zeros(root.shape[0])]), maxiter=50 * a.shape[1])
    return q


def _heldout_refits(designs, targets, a0, t, roots, folds: int) -> np.ndarray:
    """(J, 3) predictions of every patch by a constrained fit on the other folds.

    Folds are interleaved in patch order (deterministic; charts list neighbouring hues together,
    so interleaving spreads each fold over the chart).
    """
    n_patch = a0.shape[0]
    k = min(int(folds), n_patch)
    fold = np.arange(n_patch) % k
    out = np.empty((n_patch, 3))
    for f in range(k):
        test, train = fold == f, fold != f
        for c in range(3):
            q = _nnls_fit(designs[c][train], targets[c][train], roots[c])
            out[test, c] = a0[test] @ (t * q)
    return out


# ---------------------------------------------------------------- validation measures


def relative_full_scale_rmse(estimated, truth, white) -> np.ndarray:
    """(3,) RMSE over bands of an estimated response against the truth, relative to the truth's
    maximum, after scaling both so that a white diffuser reads 1 (``white`` (33,): the radiance of a
    perfect white diffuser, i.e. the light). The scale of a response is not observable in the
    white-balanced convention; its response to white is, so both are put on that scale."""
    est = check_spectral(estimated, "estimated", axis=0)
    tru = check_spectral(truth, "truth", axis=0)
    wht = check_spectral(white, "white")
    est = est / (wht @ est)[None, :]
    tru = tru / (wht @ tru)[None, :]
    return np.sqrt(np.mean((est - tru) ** 2, axis=0)) / tru.max(axis=0)


@lru_cache(maxsize=1)
def _cmfs() -> np.ndarray:
    import colour

    cmfs = colour.MSDS_CMFS["CIE 1931 2 Degree Standard Observer"]
    out = resample(cmfs.wavelengths, cmfs.values)
    out.setflags(write=False)
    return out


def chart_xyz(radiance, white) -> tuple[np.ndarray, np.ndarray]:
    """CIE 1931 2° XYZ (J, 3) of patches and of the white diffuser (3,), scaled so white has Y = 1.

    ``radiance`` (J, 33) and ``white`` (33,) on the studio grid, same units (band sums: the 10 nm
    grid is the integration rule, consistent with how the camera model integrates).
    """
    cmfs = _cmfs()
    wht = check_spectral(white, "white")
    norm = float(wht @ cmfs[:, 1])
    return check_spectral(radiance, "radiance", axis=1) @ cmfs / norm, wht @ cmfs / norm


def reprojection_delta_e(observed, predicted, radiance, white) -> np.ndarray:
    """(J,) CIEDE2000 between captured and reconstructed patch colours (thesis Fig. 4.2).

    Camera RGB is taken to XYZ by the 3 × 3 matrix that best maps the *captured* linear values to
    the patches' true XYZ under the chart's light (least squares, colour-science's
    ``matrix_colour_correction``, Cheung et al. 2004, 3 terms); captured and reconstructed values go
    through the same matrix, then to CIE L*a*b* relative to the white diffuser
    (``colour.XYZ_to_Lab``), then ``colour.delta_E(..., method="CIE 2000")``. Channel scales of the
    camera values (exposure, white balance) are absorbed by the matrix.
    """
    import colour
    from colour.characterisation import matrix_colour_correction

    obs = np.asarray(observed, dtype=float)
    pred = np.asarray(predicted, dtype=float)
    xyz, xyz_w = chart_xyz(radiance, white)
    m = matrix_colour_correction(obs, xyz, method="Cheung 2004", terms=3)
    xy_w = colour.XYZ_to_xy(xyz_w)

    def lab(rgb):
        return colour.XYZ_to_Lab(rgb @ m.T, illuminant=xy_w)

    return colour.delta_E(lab(obs), lab(pred), method="CIE 2000")
