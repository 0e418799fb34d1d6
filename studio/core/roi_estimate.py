"""Consistent ROI estimates: one melanin and hemoglobin shared by a region's texels, jointly solved.

Averaging per-texel solutions does not converge to the truth as texels are added: each texel's
nonlinear solution (cube-law lookup coordinates, bounds, a melanin held from one noisy frame)
carries a noise-induced bias that the mean keeps (issue 12; science notes §3). Here the ROI is
one estimation problem instead. For frames f = 1…F of a region of texels i,

    x_fi = w_d,fi · LUT(u, v_f) + w_s,fi · 1 + noise            (thesis §3.3-3.4)

with the melanin coordinate u shared by every texel of every frame (melanin is static over hours
to weeks, Park et al. 2002, thesis ch. 3), one hemoglobin coordinate v_f per frame, and the
per-texel diffuse (shading) and specular weights free. The weights are linear: for given (u, v_f)
they are solved exactly (variable projection, Golub & Pereyra 1973), leaving

    χ²(u, v) = Σ_f tr(M_f S_f),   M_f = I − B_f (B_fᵀB_f)⁻¹ B_fᵀ,   B_f = [LUT(u, v_f), 1]

in channels whitened by the pixel noise σ_c, with S_f = Σ_i x_fi x_fiᵀ the region's 6 × 6
scatter. So a region of any size enters only through S_f (:func:`roi_pixels`), and the solve costs
the same for 25 texels or a million. Whitened by each channel's mean noise variance over the region
(read noise plus shot/relative noise, σ_c² = σ² + (r·x_c)²), independent noise adds exactly N·I
to E[S_f], and tr(M_f·N·I) = N(6 − 2) does not depend on (u, v): the minimiser is consistent —
it converges to the noise-free solution as the region grows, which the mean of per-texel
solutions does not.

Solver: a global start from a coarse grid of the lookup surfaces (the cost over the grid is
cheap in S; where distinct (u, v) give nearly the same colours, dark skin, the grid picks the
right fold), then Levenberg-Marquardt (Moré 1978) on (u, v_1…v_F) with Kaufman's (1975)
Jacobian: per texel J_i = w_d,i ∂LUT/∂(u, v), so the reduced normal matrix is
Σ_i w_d,i² DᵀMD, again a function of S. Its inverse is the covariance of the coordinates (the
Cramér-Rao bound of the joint problem, Kay 1993 §3.7), propagated to melanin, hemoglobin and the
relative change. The lookup surfaces are the model's nodes (:attr:`SixPrimaryModel.lut`)
interpolated by cubic convolution (Keys 1981): continuous derivatives for the Gauss-Newton
steps (the per-texel kernel's bilinear cells have kinks at every node), exact at the nodes.

**Uncertainty.** ``sigma`` of a :class:`RoiEstimate` is statistical (from the stated noise, or
from the residual when that is larger: the Birge ratio √(χ²/dof), Birge 1932, the PDG scale
factor) plus, in quadrature, a model-mismatch floor (:data:`MISMATCH_FLOOR`): the lookup surfaces
hold the skin's other parameters at population values, an error that more texels do not average
away. The floor was calibrated on the tuning half of the Xiao 2016 spectra
(``benchmarks/bench_roi_estimate.py``) and its coverage checked on the held-out half.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from studio.core.primaries import SixPrimaryModel

__all__ = ["RoiPixels", "RoiEstimate", "roi_pixels", "solve_roi", "MISMATCH_FLOOR"]

#: Relative model-mismatch floor of an ROI's hemoglobin *change* (fraction of the change), added
#: in quadrature to the statistical σ of :meth:`RoiEstimate.change`: the 68.3th percentile of the
#: noise-free error of a +50 % blood change on the tuning half of the Xiao 2016 spectra (even rows)
#: through the default pair (Nikon 5100 + band-pass 500-600 + LED-B3): 0.177 for melanin held
#: from the reference ROI, 0.169 for melanin shared by the frames (1,098 spectra,
#: benchmarks/bench_roi_estimate.py; held-out coverage in docs/science.md §5).
MISMATCH_FLOOR = 0.18

_GRID = (64, 48)  # coarse start grid (melanin × hemoglobin coordinates)


@dataclass(frozen=True)
class RoiPixels:
    """Sufficient statistics of one frame's region: scatter Σ x xᵀ (6, 6) and sum Σ x (6,) of the
    ``texels`` usable texels (linear white-balanced pixel units); ``excluded`` counts the others by
    reason (NaN/inf, zero/negative, saturated)."""

    scatter: np.ndarray
    total: np.ndarray
    texels: int
    excluded: dict = field(default_factory=dict)


def roi_pixels(pixels, saturation: float | None = None) -> RoiPixels:
    """The region's :class:`RoiPixels` from its texels (..., 6) (or (..., 3): RGB only, for the
    three-primary estimate; the filtered channels are then zero). Texels with a non-finite,
    non-positive or saturated channel are left out and counted."""
    px = np.asarray(pixels, dtype=float)
    if px.ndim < 1 or px.shape[-1] not in (3, 6):
        raise ValueError(f"ROI pixels need 6 channels (R, G, B, Rf, Gf, Bf) on the last axis, got {px.shape}")
    flat = px.reshape(-1, px.shape[-1])
    finite = np.all(np.isfinite(flat), axis=1)
    positive = finite & np.all(np.where(finite[:, None], flat, 1.0) > 0.0, axis=1)
    ok = positive.copy()
    excluded = {"NaN/inf": int((~finite).sum()), "zero/negative": int((finite & ~positive).sum())}
    if saturation is not None:
        unsat = np.all(np.where(positive[:, None], flat, 0.0) < saturation, axis=1)
        excluded["saturated"] = int((positive & ~unsat).sum())
        ok &= unsat
    x = flat[ok]
    if x.shape[1] == 3:
        x = np.concatenate([x, np.zeros_like(x)], axis=1)
    return RoiPixels(x.T @ x, x.sum(axis=0), int(x.shape[0]), {k: v for k, v in excluded.items() if v})


@dataclass
class RoiEstimate:
    """Joint estimate of a region over F frames (see the module docstring).

    melanin, melanin_sigma: shared melanin volume fraction and its 1σ (σ = the given one when
    melanin was held). hemoglobin, hemoglobin_sigma (F,): volume fractions per frame.
    covariance (F, F): of the hemoglobin values (statistical, volume fraction²), including the
    shared melanin's contribution. diffuse, specular (F,): region means of the per-texel weights.
    residual (F,): RMS residual per channel (pixel units); birge: √(χ²/dof) against the stated
    noise (≈ 1 when the model and noise are right). texels (F,): texels used per frame.
    """

    melanin: float
    melanin_sigma: float
    hemoglobin: np.ndarray
    hemoglobin_sigma: np.ndarray
    covariance: np.ndarray
    diffuse: np.ndarray
    specular: np.ndarray
    residual: np.ndarray
    birge: float
    texels: np.ndarray
    mode: str
    iterations: int
    mismatch_floor: float = MISMATCH_FLOOR

    def change(self, frame: int = -1, reference: int = 0) -> tuple[float, float]:
        """Relative hemoglobin change k = Ch[frame]/Ch[reference] − 1 and its 1σ: statistical
        (delta method on the joint covariance, so the shared melanin's error largely cancels)
        and the model-mismatch floor × |k| in quadrature."""
        h = self.hemoglobin
        a, b = h[frame], h[reference]
        if not b > 0.0:  # the reference at the lookup range's end (no blood): no relative change
            return float("nan"), float("inf")
        k = a / b - 1.0
        g = np.zeros(h.size)
        g[frame] += 1.0 / b
        g[reference] -= a / b ** 2
        var = float(g @ self.covariance @ g)
        return float(k), float(np.sqrt(max(var, 0.0) + (self.mismatch_floor * k) ** 2))


# -- lookup surfaces, smoothly interpolated ------------------------------------------------------
def _keys(t):
    """Keys (1981) cubic-convolution weights (a = −½) and their derivatives for fractions t (K,)
    → (K, 4) each, for the nodes at offsets −1, 0, 1, 2."""
    t2, t3 = t * t, t * t * t
    wgt = np.stack([-0.5 * t3 + t2 - 0.5 * t, 1.5 * t3 - 2.5 * t2 + 1.0,
                    -1.5 * t3 + 2.0 * t2 + 0.5 * t, 0.5 * t3 - 0.5 * t2], axis=-1)
    der = np.stack([-1.5 * t2 + 2.0 * t - 0.5, 4.5 * t2 - 5.0 * t,
                    -4.5 * t2 + 4.0 * t + 0.5, 1.5 * t2 - t], axis=-1)
    return wgt, der


def _surfaces(model: SixPrimaryModel):
    """The lookup nodes padded for cubic convolution, and the surfaces on a coarse start grid."""
    cache = model.__dict__.setdefault("_inversion_tables", {})
    if "roi_surfaces" not in cache:
        lut = model.lut
        # linear extrapolation by one node keeps the interpolant exact for linear data at the edges
        pad = np.pad(lut, ((1, 1), (1, 1), (0, 0)), mode="reflect", reflect_type="odd")
        gu, gv = np.linspace(0.0, 1.0, _GRID[0]), np.linspace(0.0, 1.0, _GRID[1])
        uu, vv = np.meshgrid(gu, gv, indexing="ij")
        grid = _eval_nodes(pad, lut.shape, uu.ravel(), vv.ravel())[0].reshape(_GRID + (6,))
        cache["roi_surfaces"] = (pad, lut.shape, gu, gv, grid)
    return cache["roi_surfaces"]


def _eval_nodes(pad, shape, u, v):
    """Values and derivatives (K, 6) in (u, v) of the padded nodes at points u, v (K,) ∈ [0, 1]."""
    nm1, nh1 = shape[0] - 1, shape[1] - 1
    gm, gh = np.clip(u, 0.0, 1.0) * nm1, np.clip(v, 0.0, 1.0) * nh1
    i = np.minimum(gm.astype(int), nm1 - 1)
    j = np.minimum(gh.astype(int), nh1 - 1)
    wu, du = _keys(gm - i)
    wv, dv = _keys(gh - j)
    # node (i + a − 1, j + b − 1) of the LUT is pad[i + a, j + b]
    block = pad[(i[:, None] + np.arange(4))[:, :, None], (j[:, None] + np.arange(4))[:, None, :]]  # (K,4,4,6)
    val = np.einsum("ka,kb,kabc->kc", wu, wv, block)
    d_u = np.einsum("ka,kb,kabc->kc", du, wv, block) * nm1
    d_v = np.einsum("ka,kb,kabc->kc", wu, dv, block) * nh1
    return val, d_u, d_v


def _eval(surfaces, u, v):
    """Values and derivatives (K, 6) of the surfaces at points (u, v) (K,)."""
    pad, shape = surfaces[0], surfaces[1]
    return _eval_nodes(pad, shape, np.atleast_1d(np.asarray(u, float)), np.atleast_1d(np.asarray(v, float)))


def _frame_terms(L, S, w, specular: bool):
    """Per-frame variable-projection pieces for surface values L (F, C) (whitened by w (F, C)).

    Returns cost (F,), G⁻¹ (F, k, k), B (F, C, k), A = S B (F, C, k), Ww = Σ_i w_i w_iᵀ (F, k, k).
    """
    Lw = L * w
    if specular:
        B = np.stack([Lw, np.broadcast_to(w, L.shape)], axis=-1)
    else:
        B = Lw[..., None]
    G = np.einsum("fck,fcl->fkl", B, B)
    Gi = np.linalg.inv(G)
    A = S @ B
    H = np.einsum("fck,fcl->fkl", B, A)
    cost = np.trace(S, axis1=1, axis2=2) - np.einsum("fkl,flk->f", Gi, H)
    Ww = Gi @ H @ Gi
    return cost, Gi, B, A, Ww


def _grid_cost(grid, S, w, specular: bool):
    """χ² of one frame over the start grid (Gu, Gv) (same algebra as :func:`_frame_terms`)."""
    Lw = grid * w
    sl = np.einsum("...c,cd,...d->...", Lw, S, Lw)  # LᵀSL
    ll = np.einsum("...c,...c->...", Lw, Lw)
    tr = np.trace(S)
    if not specular:
        return tr - sl / ll
    s1 = S @ w
    ls1 = Lw @ s1
    one = w @ s1
    lw1 = Lw @ w
    ww = w @ w
    det = ll * ww - lw1 ** 2
    # tr(G⁻¹H), G = [[ll, lw1], [lw1, ww]], H = [[sl, ls1], [ls1, one]]
    return tr - (ww * sl - 2 * lw1 * ls1 + ll * one) / det


def solve_roi(frames, model: SixPrimaryModel, *, mode: str = "six", melanin: float | None = None,
              melanin_sigma: float = 0.0, noise=0.0015, relative_noise: float = 0.0, iterations: int = 30,
              mismatch_floor: float = MISMATCH_FLOOR) -> RoiEstimate:
    """Jointly estimate a region's melanin and per-frame hemoglobin (module docstring).

    Parameters
    ----------
    frames : a :class:`RoiPixels` or a sequence of them (the region in F frames), or texels
        (N, 6) / (F, N, 6).
    model : the camera pair's :class:`SixPrimaryModel`.
    mode : ``"six"`` (specular free) or ``"three"`` (RGB only, w_s = 0: the cross-polarised
        baseline).
    melanin : hold melanin at this volume fraction (temporal mode: from the neutral take, e.g. a
        previous :func:`solve_roi` over its frames) with 1σ ``melanin_sigma``, propagated into
        the hemoglobin covariance; ``None`` solves it, shared by all frames.
    noise : per-channel pixel noise σ (linear units), scalar or (6,): read noise.
    relative_noise : noise σ as a fraction of the pixel value (shot noise, or the semi-synthetic
        protocol's relative noise); the two add in variance, σ_c² = noise² + (relative·x_c)².
    """
    if mode not in ("six", "three"):
        raise ValueError(f"ROI mode must be 'six' or 'three' (temporal: give melanin), got {mode!r}")
    if isinstance(frames, RoiPixels):
        frames = [frames]
    elif isinstance(frames, np.ndarray):
        frames = [roi_pixels(frames)] if frames.ndim == 2 else [roi_pixels(a) for a in frames]
    # a sequence may mix RoiPixels and texel arrays of different sizes (one per frame)
    frames = [f if isinstance(f, RoiPixels) else roi_pixels(f) for f in frames]
    if not frames:
        raise ValueError("solve_roi needs at least one frame")
    empty = [i for i, f in enumerate(frames) if f.texels == 0]
    if empty:
        raise ValueError(f"ROI has no usable texels in frame(s) {empty} (all masked: "
                         f"{[frames[i].excluded for i in empty]})")
    ch = slice(0, 3) if mode == "three" else slice(0, 6)
    specular = mode == "six"
    n = np.array([f.texels for f in frames], float)
    F = len(frames)
    raw = np.stack([f.scatter[ch, ch] for f in frames])  # (F, C, C)
    absolute = np.broadcast_to(np.asarray(noise, float), (6,))[ch]
    if np.any(absolute < 0) or relative_noise < 0 or (np.any(absolute == 0) and relative_noise == 0):
        raise ValueError("noise must be positive (pixel units; or give relative_noise)")
    # per frame and channel the region's mean noise variance: Σ_i σ²_ic / N, so that the whitened
    # noise adds exactly N·I to E[S] however the texels' values (and shot noise) differ
    mean_sq = np.diagonal(raw, axis1=1, axis2=2) / n[:, None] / (1.0 + relative_noise ** 2)
    sigma = np.sqrt(absolute ** 2 + relative_noise ** 2 * mean_sq)  # (F, C)
    w = 1.0 / sigma
    S = raw * w[:, :, None] * w[:, None, :]  # whitened scatter
    surf = _surfaces(model)
    gu, gv, grid = surf[2], surf[3], surf[4]
    grid = grid[..., ch]
    free_u = melanin is None

    # global start on the coarse grid
    costs = np.stack([_grid_cost(grid, S[f], w[f], specular) for f in range(F)]) if free_u else None
    if free_u:
        iu = int(np.argmin(costs.min(axis=2).sum(axis=0)))
        u = float(gu[iu])
        v = gv[np.argmin(costs[:, iu, :], axis=1)].astype(float)
    else:  # the start along v at the held melanin
        u = float(model.u_from_melanin(melanin))
        line = _eval(surf, np.full(gv.size, u), gv)[0][:, ch]
        v = gv[np.argmin(np.stack([_grid_cost(line, S[f], w[f], specular) for f in range(F)]), axis=1)]

    def evaluate(u, v):
        L, du, dv = _eval(surf, np.full(F, u), v)
        L, du, dv = L[:, ch], du[:, ch], dv[:, ch]
        cost, Gi, B, A, Ww = _frame_terms(L, S, w, specular)
        # Σ_i w_d,i r_i = B Ww[:, 0] − A G⁻¹ e₀ ; M = I − B G⁻¹ Bᵀ
        wr = np.einsum("fck,fk->fc", B, Ww[:, :, 0]) - np.einsum("fck,fk->fc", A, Gi[:, :, 0])
        M = np.eye(L.shape[1]) - np.einsum("fck,fkl,fdl->fcd", B, Gi, B)
        D = np.stack([du * w, dv * w], axis=-1)  # (F, C, 2) whitened
        h = Ww[:, 0, 0][:, None, None] * np.einsum("fck,fcd,fdl->fkl", D, M, D)  # (F, 2, 2)
        g = np.einsum("fck,fc->fk", D, wr)  # (F, 2)
        # assemble over θ = (u, v_1…v_F)
        Hf = np.zeros((F + 1, F + 1))
        gf = np.zeros(F + 1)
        idx = np.arange(F) + 1
        Hf[0, 0] = h[:, 0, 0].sum()
        Hf[0, idx] = Hf[idx, 0] = h[:, 0, 1]
        Hf[idx, idx] = h[:, 1, 1]
        gf[0] = g[:, 0].sum()
        gf[idx] = g[:, 1]
        return float(cost.sum()), cost, Hf, gf, Ww, Gi, A

    cost, costs_f, H, g, Ww, Gi, A = evaluate(u, v)
    lam = 1e-3
    it = 0
    sl = slice(0, F + 1) if free_u else slice(1, F + 1)
    for it in range(1, iterations + 1):
        Hs, gs = H[sl, sl], g[sl]
        d = np.diag(Hs).copy()
        step = np.linalg.solve(Hs + lam * np.diag(np.maximum(d, 1e-12)), -gs)
        theta = np.concatenate([[u], v])
        new = theta.copy()
        new[sl] = np.clip(theta[sl] + step, 0.0, 1.0)
        ncost, ncosts_f, nH, ng, nWw, nGi, nA = evaluate(new[0], new[1:])
        if ncost <= cost:
            moved = new - theta
            u, v = float(new[0]), new[1:]
            cost, costs_f, H, g, Ww, Gi, A = ncost, ncosts_f, nH, ng, nWw, nGi, nA
            lam = max(lam / 10.0, 1e-9)
            # converged: the step is far below the statistical uncertainty of the coordinates
            if float(moved[sl] @ Hs @ moved[sl]) < 1e-4 or np.abs(moved).max() < 1e-10:
                break
        else:
            lam *= 10.0
            if lam > 1e8:
                break

    # covariance of the coordinates (whitened problem: σ = 1) and the Birge ratio
    dof = max(float(n.sum() * (sigma.shape[1] - (2 if specular else 1)) - (F + (1 if free_u else 0))), 1.0)
    birge = float(np.sqrt(max(cost, 0.0) / dof))
    scale = max(birge, 1.0) ** 2
    idx = np.arange(F) + 1
    if free_u:
        cov = np.linalg.pinv(H) * scale
        cov_v = cov[np.ix_(idx, idx)]
        var_u = float(cov[0, 0])
    else:
        hvv = np.diag(H)[idx]
        dvdu = -H[idx, 0] / hvv
        su = 0.0 if melanin_sigma == 0 else float(
            melanin_sigma / (3.0 * model.melanin_max * max(u, 1e-6) ** 2))
        cov_v = np.diag(scale / hvv) + np.outer(dvdu, dvdu) * su ** 2
        var_u = su ** 2
    hb = model.hemoglobin_max * v ** 3
    jac_v = 3.0 * model.hemoglobin_max * v ** 2
    cov_hb = cov_v * np.outer(jac_v, jac_v)
    mel = float(model.melanin_max * u ** 3)
    mel_sigma = float(3.0 * model.melanin_max * u ** 2 * np.sqrt(max(var_u, 0.0))) if free_u else float(melanin_sigma)
    # region means of the per-texel weights: Σ_i w_i = G⁻¹ Bᵀ Σ_i x_i (whitened pixels)
    L, _, _ = _eval(surf, np.full(F, u), v)
    tot = np.stack([f.total[ch] for f in frames]) * w
    Bm = np.stack([L[:, ch] * w] + ([w] if specular else []), axis=-1)
    mean_w = np.einsum("fkl,fcl,fc->fk", Gi, Bm, tot) / n[:, None]
    residual = np.sqrt(np.maximum(costs_f, 0.0) / (n * sigma.shape[1])) * np.sqrt(np.mean(sigma ** 2, axis=1))
    return RoiEstimate(melanin=mel, melanin_sigma=mel_sigma, hemoglobin=hb,
                       hemoglobin_sigma=np.sqrt(np.maximum(np.diag(cov_hb), 0.0)), covariance=cov_hb,
                       diffuse=mean_w[:, 0], specular=mean_w[:, 1] if specular else np.zeros(F),
                       residual=residual, birge=birge, texels=n.astype(int),
                       mode=mode if free_u else "temporal", iterations=it, mismatch_floor=float(mismatch_floor))
