"""Compiled kernels of the two-layer Kubelka-Munk skin model, with analytic derivatives.

One implementation serves both :meth:`studio.core.skin.SkinModel.reflectance` and the batched
spectral fit, so the model that is fitted is exactly the model that is rendered.

Light transport (λ in nm, coefficients in mm⁻¹, thickness in mm):

* Kubelka-Munk coefficients from transport coefficients (van Gemert et al. 1989, "Skin optics",
  IEEE Trans. Biomed. Eng. 36(12):1146, eq. 12): K = 2·μa, S = ¾·μs′ − ¼·μa. The relation is
  derived for μs′ ≫ μa; where absorption dominates (the hemoglobin Soret band in blood-rich
  dermis) S would turn negative, so below τ = 0.1·¾μs′ it is continued smoothly as
  τ·exp((S−τ)/τ) (C¹, positive). Reflectance there is small either way.
* A layer of thickness d (Kubelka 1948): a = (S+K)/S, b = √(a²−1), x = b·S·d,
  R = sinh x / (a sinh x + b cosh x), T = b / (a sinh x + b cosh x); evaluated with tanh/sech so
  thick layers do not overflow. A semi-infinite layer: R∞ = a − b.
* Two layers (Kubelka 1954): R = R₁ + T₁²R₂ / (1 − R₁R₂).

Parameter vector order (``PARAM_NAMES`` in :mod:`studio.core.skin`): melanin Cm, melanin blend βm,
hemoglobin Ch, oxygenation γ, epidermis thickness d (mm), scattering scale s, Mie power bM,
dermis scattering ratio sd, surface reflectance ρs. Spectral tables per fine wavelength: eumelanin,
pheomelanin, baseline, oxy-, deoxyhemoglobin absorption (mm⁻¹) and the scattering basis
(Rayleigh part a′·f_Ray·x⁻⁴, Mie amplitude a′·(1−f_Ray), x = λ/500 nm), see :func:`studio.core.skin.SkinModel`.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

N_PARAMS = 9
# Table rows (tables[k, i] at fine wavelength i)
T_EU, T_PHEO, T_BASE, T_OXY, T_DEOXY, T_RAY, T_MIE, T_X = range(8)
N_TABLES = 8

# error_model="numpy": float errors give inf/nan like numpy instead of raising inside the kernel
_jit = dict(nogil=True, cache=True, error_model="numpy")


@nb.njit(**_jit)
def _km_s(mua, mus):
    """KM scattering S and its partials (dS/dmua, dS/dmus), smoothly kept positive."""
    s_raw = 0.75 * mus - 0.25 * mua
    tau = 0.075 * mus
    if s_raw >= tau:
        return s_raw, -0.25, 0.75
    e = math.exp((s_raw - tau) / tau)
    s = max(tau * e, 1e-12 * tau)  # e underflows to 0 when absorption dwarfs scattering
    # d/dmua: e * d(s_raw)/dmua ; d/dmus: tau' e + tau e * d((s_raw - tau)/tau)/dmus
    ds_dmua = e * -0.25
    dtau = 0.075
    dq_dmus = ((0.75 - dtau) * tau - (s_raw - tau) * dtau) / (tau * tau)
    ds_dmus = dtau * e + tau * e * dq_dmus
    return s, ds_dmua, ds_dmus


@nb.njit(**_jit)
def _km_ab(mua, mus):
    """a, b and partials (da/dmua, da/dmus, db/dmua, db/dmus), plus S and its partials."""
    s, ds_a, ds_s = _km_s(mua, mus)
    k = 2.0 * mua
    a = 1.0 + k / s
    da_a = 2.0 / s - k / (s * s) * ds_a
    da_s = -k / (s * s) * ds_s
    b = math.sqrt(max(a * a - 1.0, 1e-12))
    db_da = a / b
    return a, b, da_a, da_s, db_da * da_a, db_da * da_s, s, ds_a, ds_s


@nb.njit(**_jit)
def km_rinf(mua, mus):
    """Semi-infinite layer: R∞ and (dR/dmua, dR/dmus)."""
    a, b, da_a, da_s, db_a, db_s, _, _, _ = _km_ab(mua, mus)
    return a - b, da_a - db_a, da_s - db_s


@nb.njit(**_jit)
def km_layer(mua, mus, d):
    """Finite layer of thickness d (mm): R, T and their partials wrt (mua, mus, d)."""
    a, b, da_a, da_s, db_a, db_s, s, ds_a, ds_s = _km_ab(mua, mus)
    x = b * s * d
    th = math.tanh(x)
    sech = 1.0 / math.cosh(x) if x < 350.0 else 0.0
    sech2 = sech * sech
    q = a * th + b
    r = th / q
    t = b * sech / q
    # partials of x
    dx_a = d * (db_a * s + b * ds_a)
    dx_s = d * (db_s * s + b * ds_s)
    dx_d = b * s
    out = np.empty(9)
    out[0] = r
    out[1] = t
    # (dmua, dmus, dd) for R then T
    for j in range(3):
        if j == 0:
            da, db, dx = da_a, db_a, dx_a
        elif j == 1:
            da, db, dx = da_s, db_s, dx_s
        else:
            da, db, dx = 0.0, 0.0, dx_d
        dq = da * th + a * sech2 * dx + db
        out[2 + j] = (sech2 * dx * q - th * dq) / (q * q)
        out[5 + j] = (db * sech - b * sech * th * dx) / q - b * sech * dq / (q * q)
    return out


@nb.njit(**_jit)
def skin_point(p, tables, i, with_grad, grad):
    """Reflectance at fine wavelength i for parameters p (9,); fills grad (9,) if with_grad."""
    cm, bm, ch, g, d, s, bmie, sd, rho = p[0], p[1], p[2], p[3], p[4], p[5], p[6], p[7], p[8]
    eu, ph, base = tables[T_EU, i], tables[T_PHEO, i], tables[T_BASE, i]
    oxy, deo = tables[T_OXY, i], tables[T_DEOXY, i]
    ray, mie, x = tables[T_RAY, i], tables[T_MIE, i], tables[T_X, i]
    mel = bm * eu + (1.0 - bm) * ph
    mua_e = cm * mel + (1.0 - cm) * base
    hb = g * oxy + (1.0 - g) * deo
    mua_d = ch * hb + (1.0 - ch) * base
    # scattering: mus' = s * (ray + mie * x^-bM), ray = a' f_Ray x^-4, mie = a' (1 - f_Ray)
    xp = x ** (-bmie)
    jb = ray + mie * xp
    mus_e = s * jb
    mus_d = sd * mus_e
    lay = km_layer(mua_e, mus_e, d)
    r1, t1 = lay[0], lay[1]
    r2, dr2_a, dr2_s = km_rinf(mua_d, mus_d)
    den = 1.0 - r1 * r2
    refl = r1 + t1 * t1 * r2 / den + rho
    if with_grad:
        dR_dr1 = 1.0 + t1 * t1 * r2 * r2 / (den * den)
        dR_dt1 = 2.0 * t1 * r2 / den
        dR_dr2 = t1 * t1 / (den * den)
        # epidermis partials
        dR_dmua_e = dR_dr1 * lay[2] + dR_dt1 * lay[5]
        dR_dmus_e = dR_dr1 * lay[3] + dR_dt1 * lay[6]
        dR_dd = dR_dr1 * lay[4] + dR_dt1 * lay[7]
        dR_dmua_d = dR_dr2 * dr2_a
        dR_dmus_d = dR_dr2 * dr2_s
        dj_db = mie * xp * (-math.log(x))
        grad[0] = dR_dmua_e * (mel - base)
        grad[1] = dR_dmua_e * cm * (eu - ph)
        grad[2] = dR_dmua_d * (hb - base)
        grad[3] = dR_dmua_d * ch * (oxy - deo)
        grad[4] = dR_dd
        grad[5] = dR_dmus_e * jb + dR_dmus_d * sd * jb
        grad[6] = (dR_dmus_e * s + dR_dmus_d * sd * s) * dj_db
        grad[7] = dR_dmus_d * mus_e
        grad[8] = 1.0
    return refl


@nb.njit(parallel=True, **_jit)
def reflectance_bands(params, tables, band_idx, band_w):
    """Band-averaged reflectance for params (N, 9) → (N, n_bands).

    band_idx/band_w (n_bands, k): the fine samples each band averages and their weights.
    """
    n = params.shape[0]
    nb_, kk = band_idx.shape
    nf = tables.shape[1]
    out = np.empty((n, nb_))
    for m in nb.prange(n):
        fine = np.empty(nf)
        g = np.empty(N_PARAMS)
        p = params[m]
        for i in range(nf):
            fine[i] = skin_point(p, tables, i, False, g)
        for j in range(nb_):
            acc = 0.0
            for q in range(kk):
                acc += band_w[j, q] * fine[band_idx[j, q]]
            out[m, j] = acc
    return out


@nb.njit(**_jit)
def _bands_and_jac(p, tables, band_idx, band_w, fine, fine_g, bands, jac):
    nf = tables.shape[1]
    nb_, kk = band_idx.shape
    g = np.empty(N_PARAMS)
    for i in range(nf):
        fine[i] = skin_point(p, tables, i, True, g)
        for k in range(N_PARAMS):
            fine_g[i, k] = g[k]
    for j in range(nb_):
        acc = 0.0
        for k in range(N_PARAMS):
            jac[j, k] = 0.0
        for q in range(kk):
            w = band_w[j, q]
            i = band_idx[j, q]
            acc += w * fine[i]
            for k in range(N_PARAMS):
                jac[j, k] += w * fine_g[i, k]
        bands[j] = acc


@nb.njit(parallel=True, **_jit)
def reflectance_bands_jac(params, tables, band_idx, band_w):
    """Band reflectance (N, B) and its Jacobian (N, B, 9) wrt the physical parameters."""
    n = params.shape[0]
    nb_ = band_idx.shape[0]
    nf = tables.shape[1]
    out = np.empty((n, nb_))
    jac = np.empty((n, nb_, N_PARAMS))
    for m in nb.prange(n):
        fine = np.empty(nf)
        fine_g = np.empty((nf, N_PARAMS))
        _bands_and_jac(params[m], tables, band_idx, band_w, fine, fine_g, out[m], jac[m])
    return out, jac


@nb.njit(**_jit)
def chol_solve(a, b):
    """Solve a·x = b in place (x → b) for a small symmetric positive-definite a (overwritten)."""
    n = a.shape[0]
    for j in range(n):
        acc = a[j, j]
        for k in range(j):
            acc -= a[j, k] * a[j, k]
        if acc <= 0.0:
            acc = 1e-300
        a[j, j] = math.sqrt(acc)
        for i in range(j + 1, n):
            acc = a[i, j]
            for k in range(j):
                acc -= a[i, k] * a[j, k]
            a[i, j] = acc / a[j, j]
    for i in range(n):
        acc = b[i]
        for k in range(i):
            acc -= a[i, k] * b[k]
        b[i] = acc / a[i, i]
    for i in range(n - 1, -1, -1):
        acc = b[i]
        for k in range(i + 1, n):
            acc -= a[k, i] * b[k]
        b[i] = acc / a[i, i]


# -- parameter transform: physical p in (lo, hi) <-> unbounded u ---------------------------------
@nb.njit(**_jit)
def _to_phys(u, lo, hi, logscale):
    """p = lo + (hi-lo)·σ(u) (linear) or exp(ln lo + (ln hi − ln lo)·σ(u)) (log); and dp/du."""
    sg = 1.0 / (1.0 + math.exp(-u))
    dsg = sg * (1.0 - sg)
    if logscale:
        llo, lhi = math.log(lo), math.log(hi)
        p = math.exp(llo + (lhi - llo) * sg)
        return p, p * (lhi - llo) * dsg
    return lo + (hi - lo) * sg, (hi - lo) * dsg


@nb.njit(parallel=True, **_jit)
def fit_batch(spectra, weights, p_fixed, free, lo, hi, logscale, u0, prior_sd, sigma, iters,
              tables, band_idx, band_w):
    """Levenberg-Marquardt MAP fit of many spectra at once (one spectrum per parallel task).

    spectra (N, B) measured band reflectance; weights (N, B) per-band weights (0 = ignore);
    p_fixed (9,) values of parameters that are not free; free (F,) indices of free parameters;
    lo/hi/logscale/u0/prior_sd (F,) bounds, transform and Gaussian prior (in u) of the free ones;
    sigma: reflectance noise scale of the data term. Returns u (N, F), params (N, 9), rmse (N,),
    n_iter (N,). Minimises Σ w·((R−y)/σ)² + Σ ((u−u0)/prior_sd)².
    """
    n, nb_ = spectra.shape
    nfree = free.shape[0]
    nf = tables.shape[1]
    out_u = np.empty((n, nfree))
    out_p = np.empty((n, N_PARAMS))
    out_rmse = np.empty(n)
    out_it = np.zeros(n, dtype=np.int64)
    for m in nb.prange(n):
        fine = np.empty(nf)
        fine_g = np.empty((nf, N_PARAMS))
        bands = np.empty(nb_)
        jac = np.empty((nb_, N_PARAMS))
        p = p_fixed.copy()
        u = u0.copy()
        dpdu = np.empty(nfree)
        jtj = np.empty((nfree, nfree))
        jtr = np.empty(nfree)
        a_mat = np.empty((nfree, nfree))
        step = np.empty(nfree)
        u_prev = u.copy()
        y = spectra[m]
        w = weights[m]
        lam = 1e-2
        cost = 1e300
        for it in range(iters + 1):
            for k in range(nfree):
                p[free[k]], dpdu[k] = _to_phys(u[k], lo[k], hi[k], logscale[k])
            _bands_and_jac(p, tables, band_idx, band_w, fine, fine_g, bands, jac)
            c = 0.0
            for j in range(nb_):
                rj = (bands[j] - y[j]) / sigma
                c += w[j] * rj * rj
            for k in range(nfree):
                rk = (u[k] - u0[k]) / prior_sd[k]
                c += rk * rk
            if it > 0:
                if c < cost:
                    lam = max(lam * 0.3, 1e-7)
                else:  # reject: restore the previous point and damp more
                    for k in range(nfree):
                        u[k] = u_prev[k]
                    lam = min(lam * 10.0, 1e7)
                    for k in range(nfree):
                        p[free[k]], dpdu[k] = _to_phys(u[k], lo[k], hi[k], logscale[k])
                    _bands_and_jac(p, tables, band_idx, band_w, fine, fine_g, bands, jac)
                    c = cost
            cost = c
            if it == iters:
                break
            # normal equations in u
            for a in range(nfree):
                jtr[a] = (u[a] - u0[a]) / (prior_sd[a] * prior_sd[a])
                for b in range(nfree):
                    jtj[a, b] = 0.0
                jtj[a, a] = 1.0 / (prior_sd[a] * prior_sd[a])
            for j in range(nb_):
                if w[j] == 0.0:
                    continue
                rj = (bands[j] - y[j]) / sigma
                for a in range(nfree):
                    ja = jac[j, free[a]] * dpdu[a] / sigma
                    jtr[a] += w[j] * ja * rj
                    for b in range(a + 1):
                        jtj[a, b] += w[j] * ja * jac[j, free[b]] * dpdu[b] / sigma
            for a in range(nfree):
                for b in range(a):
                    jtj[b, a] = jtj[a, b]
            for a in range(nfree):
                for b in range(nfree):
                    a_mat[a, b] = jtj[a, b]
                a_mat[a, a] *= 1.0 + lam
                step[a] = -jtr[a]
            chol_solve(a_mat, step)
            for k in range(nfree):
                u_prev[k] = u[k]
                u[k] += step[k]
            out_it[m] = it + 1
        for k in range(nfree):
            out_u[m, k] = u[k]
        for k in range(N_PARAMS):
            out_p[m, k] = p[k]
        sq = 0.0
        cnt = 0.0
        for j in range(nb_):
            if w[j] > 0.0:
                d_ = bands[j] - y[j]
                sq += d_ * d_
                cnt += 1.0
        out_rmse[m] = math.sqrt(sq / max(cnt, 1.0))
    return out_u, out_p, out_rmse, out_it
