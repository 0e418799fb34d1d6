"""Compiled per-texel inversion of I = w_d·LUT(u, v) + w_s·1 (see :mod:`studio.core.chromophores`).

Unknowns per texel: melanin coordinate u and hemoglobin coordinate v (the cube-law coordinates of
the lookup surfaces, in [0, 1]), diffuse weight w_d and specular weight w_s. Modes:

* ``MODE_SIX``: all four from the six channels.
* ``MODE_THREE``: u, v, w_d from the clear camera's RGB, w_s = 0 (the cross-polarised baseline).
* ``MODE_TEMPORAL``: u fixed per texel (from a reference frame); v, w_d, w_s from six channels.

**Variable projection** (Golub & Pereyra 1973, with Kaufman's 1975 Jacobian): for given (u, v)
the weights w = (w_d, w_s) are linear and solved exactly from B = [LUT(u, v), 1]; Gauss-Newton then
runs on (u, v) alone with the reduced normal matrix JᵀJ − JᵀB(BᵀB)⁻¹BᵀJ (a 2×2 Schur complement;
1×1 in temporal mode), whose inverse is also the (u, v) block of the full 4-parameter covariance,
so the per-texel uncertainty comes for free. A step that raises the cost is halved (backtracking).

The lookup is bilinear on a fine grid with analytic cell derivatives. **Start**: the pixel minus its
channel mean, normalised, is invariant to w_d and w_s; its two principal coordinates index a table
whose cells list up to ``K`` candidate (u, v) — several where the invariant map folds (dark skin,
where distinct (u, v) give nearly the same colours) — and the candidate with the lowest
variable-projection cost is refined. Three-channel mode indexes the table by chromaticity.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

MODE_SIX, MODE_THREE, MODE_TEMPORAL = 0, 1, 2

STATUS_OK = 0
STATUS_NONFINITE = 1
STATUS_NONPOSITIVE = 2
STATUS_SATURATED = 3
STATUS_RANGE = 4  # solution on the edge of the lookup range (value clamped)
STATUS_NO_REFERENCE = 5  # temporal mode: the reference has no melanin for this texel
STATUS_NAMES = {STATUS_OK: "ok", STATUS_NONFINITE: "NaN/inf", STATUS_NONPOSITIVE: "zero/negative",
                STATUS_SATURATED: "saturated", STATUS_RANGE: "at lookup range limit",
                STATUS_NO_REFERENCE: "no reference melanin"}

# output maps (rows of the (N_OUT, N) float32 result); U and V are the LUT coordinates
O_HB, O_MEL, O_WD, O_WS, O_RES, O_SIG_HB, O_SIG_MEL, O_U, O_V = range(9)
N_OUT = 9

# Iterations stop once the next Gauss-Newton step is below this fraction of the 1-σ statistical
# uncertainty of the coordinate (or below the absolute tolerance): refining further changes the
# estimate by less than its noise. Noise-free validation passes a small ``noise``.
STEP_OF_SIGMA = 0.02
# ... and once a step lowers the cost by less than STOP_DCOST·σ² (Δχ² = 0.01: the estimate moved
# by ≈ 0.1σ), or a trial step shorter than √STOP_M2·σ (in the covariance metric) fails to lower it.
# Without these two rules the bilinear surfaces' kinks between cells made Gauss-Newton zigzag on
# ill-conditioned texels (dark skin, noise) up to the iteration cap, each failed step halved 8
# times: 10.5 lookups per texel on population textures against 3.7 on the built-in face
# (benchmarks/bench_inversion.py, the population textures).
STOP_DCOST = 0.01
STOP_M2 = 0.01

# Temporal mode: most lookup cells the search may jump at once (see invert_temporal). 16 of the
# 191 hemoglobin cells ≈ a +50 % blood change at typical skin; larger changes take a few jumps.
MAX_JUMP = 16

# fastmath without "nnan"/"ninf": the kernels test for NaN/inf (masking, missing references), and
# LLVM would fold those tests away under the full fastmath contract.
_FAST = {"nsz", "arcp", "contract", "afn", "reassoc"}
_jit = dict(nogil=True, cache=True, fastmath=_FAST, error_model="numpy")
# Helpers are inlined at numba-IR level: it makes the kernel ≈2x faster (scratch arrays become
# locals). Each is called from ONE site in invert_texels: inlining a helper at several call sites
# multiplied compile time by ~15.
_inl = dict(_jit, inline="always")
CHUNK = 2048


@nb.njit(**_inl)
def _lut_eval(lut, u, v, nch, val, du, dv):
    """Bilinear value and derivatives of the LUT at (u, v) ∈ [0, 1]² for nch channels."""
    nm1 = lut.shape[0] - 1
    nh1 = lut.shape[1] - 1
    gm = u * nm1
    gh = v * nh1
    i = min(int(gm), nm1 - 1)
    j = min(int(gh), nh1 - 1)
    fm = gm - i
    fh = gh - j
    for c in range(nch):
        a = lut[i, j, c]
        b = lut[i + 1, j, c]
        cc = lut[i, j + 1, c]
        d = lut[i + 1, j + 1, c]
        x = a - b - cc + d
        val[c] = a + (b - a) * fm + (cc - a) * fh + x * fm * fh
        du[c] = ((b - a) + x * fh) * nm1
        dv[c] = ((cc - a) + x * fm) * nh1


@nb.njit(**_inl)
def _weights(pix, val, nch, spec):
    """Exact (w_d, w_s, cost, s_ll, s_l) for fixed LUT values (w_s = 0 when not spec)."""
    s_ll = 0.0
    s_l = 0.0
    s_lp = 0.0
    s_p = 0.0
    for c in range(nch):
        s_ll += val[c] * val[c]
        s_l += val[c]
        s_lp += val[c] * pix[c]
        s_p += pix[c]
    if spec:
        det = s_ll * nch - s_l * s_l
        if det <= 1e-30:
            wd = s_lp / max(s_ll, 1e-30)
            ws = 0.0
        else:
            wd = (s_lp * nch - s_l * s_p) / det
            ws = (s_ll * s_p - s_l * s_lp) / det
    else:
        wd = s_lp / max(s_ll, 1e-30)
        ws = 0.0
    cost = 0.0
    for c in range(nch):
        r = wd * val[c] + ws - pix[c]
        cost += r * r
    return wd, ws, cost, s_ll, s_l


@nb.njit(**_inl)
def _reduced_normal(pix, val, du, dv, nch, spec, wd, ws, s_ll, s_l):
    """Reduced normal matrix (a, b, c) = [[a, b], [b, c]] and gradient (gu, gv) in (u, v)."""
    # J columns: wd*du, wd*dv ; B columns: val, 1 (only val when not spec)
    juu = 0.0
    juv = 0.0
    jvv = 0.0
    gu = 0.0
    gv = 0.0
    bu0 = 0.0  # val·Ju
    bv0 = 0.0  # val·Jv
    bu1 = 0.0  # 1·Ju
    bv1 = 0.0  # 1·Jv
    for c in range(nch):
        ju = wd * du[c]
        jv = wd * dv[c]
        r = wd * val[c] + ws - pix[c]
        juu += ju * ju
        juv += ju * jv
        jvv += jv * jv
        gu += ju * r
        gv += jv * r
        bu0 += val[c] * ju
        bv0 += val[c] * jv
        bu1 += ju
        bv1 += jv
    if spec:
        # (BᵀB)⁻¹ = 1/det [[n, -s_l], [-s_l, s_ll]]
        det = s_ll * nch - s_l * s_l
        if det > 1e-30:
            inv00 = nch / det
            inv01 = -s_l / det
            inv11 = s_ll / det
            a = juu - (bu0 * (inv00 * bu0 + inv01 * bu1) + bu1 * (inv01 * bu0 + inv11 * bu1))
            b = juv - (bu0 * (inv00 * bv0 + inv01 * bv1) + bu1 * (inv01 * bv0 + inv11 * bv1))
            c_ = jvv - (bv0 * (inv00 * bv0 + inv01 * bv1) + bv1 * (inv01 * bv0 + inv11 * bv1))
            return a, b, c_, gu, gv
    inv = 1.0 / max(s_ll, 1e-30)
    return juu - bu0 * bu0 * inv, juv - bu0 * bv0 * inv, jvv - bv0 * bv0 * inv, gu, gv


@nb.njit(**_inl)
def _read_texel(pixels, t, nch, saturation, pix):
    """Copy texel t's first nch channels into pix; STATUS_* of the worst problem found
    (NaN/inf first, then zero/negative, then saturated)."""
    st = STATUS_OK
    for c in range(nch):
        x = float(pixels[t, c])
        pix[c] = x
        if not math.isfinite(x):
            st = STATUS_NONFINITE
        elif st == STATUS_OK:
            if x <= 0.0:
                st = STATUS_NONPOSITIVE
            elif x >= saturation:
                st = STATUS_SATURATED
    return st


@nb.njit(**_inl)
def _start(pix, nch, mode, lut, cand, feat_mean, feat_axes, q_lo, q_inv_step, f, val, alt):
    """Best candidate (u, v, cost) from the invariant-feature table; the next best → alt (u, v, cost).

    A degenerate pixel (grey after removing the mean) gets (0.45, 0.3) and an infinite cost.
    In MODE_THREE the table is indexed by RGB chromaticity, else by the centred, normalised six.
    """
    alt[0] = -1.0
    alt[2] = np.inf
    if mode == MODE_THREE:
        s = pix[0] + pix[1] + pix[2]
        if s <= 0.0:
            return 0.45, 0.3, np.inf
        for c in range(3):
            f[c] = pix[c] / s
    else:
        m = 0.0
        for c in range(nch):
            m += pix[c]
        m /= nch
        nrm = 0.0
        for c in range(nch):
            f[c] = pix[c] - m
            nrm += f[c] * f[c]
        if nrm <= 1e-24:
            return 0.45, 0.3, np.inf
        nrm = 1.0 / math.sqrt(nrm)
        for c in range(nch):
            f[c] *= nrm
    q0 = 0.0
    q1 = 0.0
    for c in range(nch):
        q0 += feat_axes[0, c] * (f[c] - feat_mean[c])
        q1 += feat_axes[1, c] * (f[c] - feat_mean[c])
    nq = cand.shape[0]
    i = int(round((q0 - q_lo[0]) * q_inv_step[0]))
    j = int(round((q1 - q_lo[1]) * q_inv_step[1]))
    i = min(max(i, 0), nq - 1)
    j = min(max(j, 0), nq - 1)
    nm1 = lut.shape[0] - 1
    nh1 = lut.shape[1] - 1
    best = np.inf
    bu = 0.45
    bv = 0.3
    spec = mode != MODE_THREE
    for k in range(cand.shape[2]):
        cu = cand[i, j, k, 0]
        if cu < 0.0:
            break
        cv = cand[i, j, k, 1]
        iu = int(round(cu * nm1))
        iv = int(round(cv * nh1))
        for c in range(nch):
            val[c] = lut[iu, iv, c]
        wd, ws, cost, _, _ = _weights(pix, val, nch, spec)
        if wd <= 0.0:
            continue
        if cost < best:
            alt[0] = bu
            alt[1] = bv
            alt[2] = best
            best = cost
            bu = cu
            bv = cv
        elif cost < alt[2]:
            alt[0] = cu
            alt[1] = cv
            alt[2] = cost
    return bu, bv, best


@nb.njit(**_inl)
def _solve(pix, nch, mode, lut, u, v, iters, tol, noise, val, du, dv, res, bail_cost):
    """Reduced Gauss-Newton in (u, v) from a start (six- or three-channel mode).

    res ← [u, v, wd, ws, cost, var_u, var_v, edge]. Returns False without iterating when the
    starting cost exceeds ``bail_cost`` (a poor start the caller will replace), True otherwise.
    Stops when the step is shorter than tol or than STEP_OF_SIGMA of the coordinates' 1-σ
    uncertainty (noise² · diag((JᵀJ)⁻¹)).
    """
    spec = mode != MODE_THREE
    _lut_eval(lut, u, v, nch, val, du, dv)
    wd, ws, cost, s_ll, s_l = _weights(pix, val, nch, spec)
    if cost > bail_cost:
        return False
    a, b, c_, gu, gv = _reduced_normal(pix, val, du, dv, nch, spec, wd, ws, s_ll, s_l)
    k2 = (STEP_OF_SIGMA * noise) ** 2
    inv_n2 = 1.0 / (noise * noise)
    for _it in range(iters):
        # Gauss-Newton step (a tiny ridge keeps flat directions finite)
        ra = a * (1.0 + 1e-9) + 1e-18
        rc = c_ * (1.0 + 1e-9) + 1e-18
        det = ra * rc - b * b
        if det <= 0.0:
            break
        su = -(rc * gu - b * gv) / det
        sv = -(ra * gv - b * gu) / det
        # converged: the step is negligible against tol and against the uncertainty
        ln = abs(su) + abs(sv)
        if ln < tol or (su * su * det <= k2 * rc and sv * sv * det <= k2 * ra):
            break
        # trust region: no step longer than 0.25 in the unit square
        if ln > 0.25:
            su *= 0.25 / ln
            sv *= 0.25 / ln
        accepted = False
        # the step's length² in the metric of the estimate's covariance, sᵀ(JᵀJ)s / σ²: a trial
        # step this short that does not lower the cost (a kink of the bilinear surfaces between
        # cells) means the optimum is within √STOP_M2 σ = 0.1σ of the current point
        m2 = (a * su * su + 2.0 * b * su * sv + c_ * sv * sv) * inv_n2
        for _h in range(8):
            nu = min(max(u + su, 0.0), 1.0)
            nv = min(max(v + sv, 0.0), 1.0)
            _lut_eval(lut, nu, nv, nch, val, du, dv)
            nwd, nws, ncost, ns_ll, ns_l = _weights(pix, val, nch, spec)
            if ncost <= cost:
                accepted = True
                break
            if m2 <= STOP_M2:
                break
            su *= 0.5
            sv *= 0.5
            m2 *= 0.25
        if not accepted:
            _lut_eval(lut, u, v, nch, val, du, dv)
            break
        moved = abs(nu - u) + abs(nv - v)
        # a step that lowers the cost by less than STOP_DCOST·σ² changes nothing statistically
        # (Δχ² ≪ 1, Press et al. 2007 §15.5.2): the optimum is within ≈ √STOP_DCOST σ
        small = (cost - ncost) * inv_n2 <= STOP_DCOST
        u = nu
        v = nv
        wd, ws, cost, s_ll, s_l = nwd, nws, ncost, ns_ll, ns_l
        a, b, c_, gu, gv = _reduced_normal(pix, val, du, dv, nch, spec, wd, ws, s_ll, s_l)
        if moved < tol or small:  # clamped at the range edge, backtracked to nothing, or done
            break
    # covariance of (u, v): inverse of the reduced normal matrix
    det = a * c_ - b * b
    res[0] = u
    res[1] = v
    res[2] = wd
    res[3] = ws
    res[4] = cost
    res[5] = c_ / det if det > 0.0 else np.inf
    res[6] = a / det if det > 0.0 else np.inf
    res[7] = 1.0 if (u <= 0.0 or u >= 1.0 or v <= 0.0 or v >= 1.0) else 0.0
    return True


@nb.njit(parallel=True, **_jit)
def invert_texels(pixels, lut, mode, cand, feat_mean, feat_axes, q_lo, q_inv_step, saturation,
                  iters, tol, noise, retry_rms, mel_max, hb_max, out, status, base):
    """Invert N texels in six- or three-channel mode (temporal mode: :func:`invert_temporal`).

    pixels (N, 6) float32/64 (three mode reads the first 3 channels); lut (Nm, Nh, 6) float32;
    cand (Q, Q, K, 2) candidate starts (u < 0 ends a cell's list); feat_* and q_* index cand;
    noise: per-channel σ for the uncertainties and the stopping rule; retry_rms: a texel whose RMS
    residual stays above this is refined again from the next-best candidate; mel_max/hb_max:
    cube-law range tops.
    out (N_OUT, M) float32 ← hemoglobin, melanin, w_d, w_s, RMS residual, σ(hemoglobin),
    σ(melanin), u, v; status (M,) uint8 ← STATUS_*; texel t of this block goes to column
    base + t (whole arrays are passed, never column slices: a slice would change the array
    layout numba compiles for, and a block of a large texture would trigger a fresh compile).

    Up to three attempts per texel, best kept: (0) the previous texel's solution (textures are
    spatially coherent; chunks are fixed, so results do not depend on threading); (1) the table's
    best candidate when (0) is missing or explains the texel poorly; (2) the table's next-best
    candidate when the fit is still poor (a fold of the invariant map: dark skin).
    """
    n = pixels.shape[0]
    nchunks = (n + CHUNK - 1) // CHUNK
    nch = 3 if mode == MODE_THREE else 6
    nan = np.float32(np.nan)
    retry_cost = retry_rms * retry_rms * nch
    for ck in nb.prange(nchunks):
        pix = np.empty(6)
        f = np.empty(6)
        val = np.empty(6)
        du = np.empty(6)
        dv = np.empty(6)
        res = np.empty(8)
        res2 = np.empty(8)
        alt = np.empty(3)
        have_prev = False
        pu = 0.0
        pv = 0.0
        for t in range(ck * CHUNK, min(n, (ck + 1) * CHUNK)):
            st = _read_texel(pixels, t, nch, saturation, pix)
            if st != STATUS_OK:
                for k in range(N_OUT):
                    out[k, base + t] = nan
                status[base + t] = st
                have_prev = False
                continue
            alt[0] = -1.0
            have = False
            for attempt in range(3):
                bail = np.inf
                if attempt == 0:
                    if not have_prev:
                        continue
                    u0, v0 = pu, pv
                    bail = 0.25 * retry_cost
                elif attempt == 1:
                    if have and res[4] <= retry_cost:
                        break
                    u0, v0, _c = _start(pix, nch, mode, lut, cand, feat_mean, feat_axes, q_lo,
                                        q_inv_step, f, val, alt)
                else:
                    if res[4] <= retry_cost or alt[0] < 0.0:
                        break
                    u0, v0 = alt[0], alt[1]
                if _solve(pix, nch, mode, lut, u0, v0, iters, tol, noise, val, du, dv, res2, bail):
                    if not have or res2[4] < res[4]:
                        for k in range(8):
                            res[k] = res2[k]
                    have = True
            u = res[0]
            v = res[1]
            pu = u
            pv = v
            have_prev = True
            out[O_HB, base + t] = hb_max * v * v * v
            out[O_MEL, base + t] = mel_max * u * u * u
            out[O_WD, base + t] = res[2]
            out[O_WS, base + t] = res[3]
            out[O_RES, base + t] = math.sqrt(res[4] / nch)
            # σ of the physical value: d(max·x³)/dx · σ_x, σ_x = noise·√var
            out[O_SIG_HB, base + t] = 3.0 * hb_max * v * v * noise * math.sqrt(res[6])
            out[O_SIG_MEL, base + t] = 3.0 * mel_max * u * u * noise * math.sqrt(res[5])
            out[O_U, base + t] = u
            out[O_V, base + t] = v
            status[base + t] = STATUS_RANGE if res[7] > 0.0 else STATUS_OK


@nb.njit(**_inl)
def _cell_line(lut, i, fm, j, nh1, pvec, qvec):
    """For fixed u (cell row i, fraction fm), the LUT on v-cell j is the line P + Q·v (6 channels)."""
    for c in range(6):
        a = lut[i, j, c]
        b = lut[i + 1, j, c]
        cc = lut[i, j + 1, c]
        d = lut[i + 1, j + 1, c]
        p0 = a + (b - a) * fm  # value at the cell's lower v edge
        q0 = (cc - a) + (a - b - cc + d) * fm  # change across the cell
        qvec[c] = q0 * nh1
        pvec[c] = p0 - j * q0


@nb.njit(parallel=True, **_jit)
def invert_temporal(pixels, lut, ref_u, ref_v, saturation, noise, mel_max, hb_max, out, status, base):
    """Temporal mode: melanin coordinate u fixed per texel (ref_u), solve v, w_d, w_s exactly.

    For fixed u the bilinear LUT is, on each v-cell, a line P + Q·v. With z = w_d·v the model
    w_d·(P + Q·v) + w_s·1 is *linear* in (w_d, z, w_s): a 3×3 least-squares solve gives the exact
    optimum on that cell; if its v falls outside the cell, the search moves towards it from ref_v's
    cell — jumping (≤ MAX_JUMP cells) while the cells agree on the direction, then bisecting the
    bracket once one points back. No iteration tolerance: the bilinear model's optimum
    between the reference and where the lines point.
    σ(v) by the delta method on v = z/w_d from σ²·(GᵀG)⁻¹. ref_u/ref_v: LUT coordinates in [0, 1]
    (NaN where absent; a missing ref_v starts from the previous texel's v).
    Same outputs as :func:`invert_texels` (σ(melanin) is NaN: melanin is not solved).
    """
    n = pixels.shape[0]
    nchunks = (n + CHUNK - 1) // CHUNK
    nan = np.float32(np.nan)
    nm1 = lut.shape[0] - 1
    nh1 = lut.shape[1] - 1
    for ck in nb.prange(nchunks):
        pix = np.empty(6)
        pvec = np.empty(6)
        qvec = np.empty(6)
        pv = 0.3
        for t in range(ck * CHUNK, min(n, (ck + 1) * CHUNK)):
            st = _read_texel(pixels, t, 6, saturation, pix)
            u = float(ref_u[t])
            if st == STATUS_OK and not (u >= 0.0 and u <= 1.0):
                st = STATUS_NO_REFERENCE
            if st != STATUS_OK:
                for k in range(N_OUT):
                    out[k, base + t] = nan
                status[base + t] = st
                continue
            gm = u * nm1
            i = min(int(gm), nm1 - 1)
            fm = gm - i
            rv = float(ref_v[t])
            if rv >= 0.0 and rv <= 1.0:
                v0 = rv
            else:
                # no reference hemoglobin: scan every 8th node along v (melanin fixed) for a start
                best = np.inf
                v0 = pv
                for jj in range(0, nh1 + 1, 8):
                    for c in range(6):
                        pvec[c] = lut[i, jj, c] + (lut[i + 1, jj, c] - lut[i, jj, c]) * fm
                    swd, sws, scost, _a, _b = _weights(pix, pvec, 6, True)
                    if swd > 0.0 and scost < best:
                        best = scost
                        v0 = jj / nh1
            j = min(int(v0 * nh1), nh1 - 1)
            s_i = 0.0
            for c in range(6):
                s_i += pix[c]
            last_dir = 0          # the direction the search moved in before any bracket
            from_j = j
            bracket_a = -1        # cells bracketing the optimum: a points towards b, b towards a
            bracket_b = -1
            v = v0
            wd = 0.0
            ws = 0.0
            var_v = np.inf
            edge = False
            solved = False
            for _cell in range(nh1):
                _cell_line(lut, i, fm, j, nh1, pvec, qvec)
                gpp = 0.0
                gpq = 0.0
                gqq = 0.0
                gp1 = 0.0
                gq1 = 0.0
                bp = 0.0
                bq = 0.0
                for c in range(6):
                    gpp += pvec[c] * pvec[c]
                    gpq += pvec[c] * qvec[c]
                    gqq += qvec[c] * qvec[c]
                    gp1 += pvec[c]
                    gq1 += qvec[c]
                    bp += pvec[c] * pix[c]
                    bq += qvec[c] * pix[c]
                # inverse of G = [[gpp, gpq, gp1], [gpq, gqq, gq1], [gp1, gq1, 6]] by cofactors
                c00 = gqq * 6.0 - gq1 * gq1
                c01 = -(gpq * 6.0 - gq1 * gp1)
                c02 = gpq * gq1 - gqq * gp1
                c11 = gpp * 6.0 - gp1 * gp1
                c12 = -(gpp * gq1 - gpq * gp1)
                c22 = gpp * gqq - gpq * gpq
                det = gpp * c00 + gpq * c01 + gp1 * c02
                if det <= 1e-30:
                    break
                idet = 1.0 / det
                wd = (c00 * bp + c01 * bq + c02 * s_i) * idet
                z = (c01 * bp + c11 * bq + c12 * s_i) * idet
                ws = (c02 * bp + c12 * bq + c22 * s_i) * idet
                lo = j / nh1
                hi = (j + 1) / nh1
                v = z / wd if wd > 0.0 else -1.0
                # The line's optimum lies beyond the cell: move that way. While every cell points
                # the same way the search jumps to the cell the line points at (at most MAX_JUMP
                # cells: large blood changes would otherwise cost one cell solve per cell
                # crossed); once a cell points back, the optimum is bracketed between it and the
                # cell jumped from, and the bracket is bisected (cells pointing away from each
                # other enclose a minimum). So the optimum found lies between the reference and
                # where the lines point — with noise the cost along v can have several minima,
                # and blood changes are continuous from the reference frame.
                d = -1 if v < lo else (1 if v > hi else 0)
                if d != 0 and ((d < 0 and j > 0) or (d > 0 and j < nh1 - 1)):
                    if bracket_a < 0 and (last_dir == 0 or d == last_dir):
                        target = min(int(min(max(v, 0.0), 1.0) * nh1), nh1 - 1)
                        from_j = j
                        j = min(max(j + d * min(max(abs(target - j), 1), MAX_JUMP), 0), nh1 - 1)
                        last_dir = d
                        continue
                    if bracket_a < 0:     # this cell points back at the one jumped from
                        bracket_a = from_j
                        bracket_b = j
                    elif d == last_dir:   # points the way the bracket's first cell does
                        bracket_a = j
                    else:
                        bracket_b = j
                    if abs(bracket_b - bracket_a) > 1:
                        j = (bracket_a + bracket_b) // 2
                        continue
                    # neighbouring cells pointing at each other: the optimum is their shared
                    # edge (clamped below)
                if v < lo or v > hi:
                    # optimum on the cell's edge (range end, or turned back): clamp and re-solve
                    # the weights there
                    v = min(max(v, lo), hi)
                    edge = v <= 0.0 or v >= 1.0
                    sll = 0.0
                    sl = 0.0
                    slp = 0.0
                    for c in range(6):
                        lv = pvec[c] + qvec[c] * v
                        sll += lv * lv
                        sl += lv
                        slp += lv * pix[c]
                    d2 = sll * 6.0 - sl * sl
                    if d2 > 1e-30:
                        wd = (slp * 6.0 - sl * s_i) / d2
                        ws = (sll * s_i - sl * slp) / d2
                # delta method: v = z / wd
                if wd > 0.0:
                    var_v = max((c11 - 2.0 * v * c01 + v * v * c00) * idet / (wd * wd), 0.0)
                solved = True
                break
            if not solved:  # degenerate texel (no light on it): keep the start, flag the edge
                v = min(max(v0, 0.0), 1.0)
                edge = True
            cost = 0.0
            for c in range(6):
                r = wd * (pvec[c] + qvec[c] * v) + ws - pix[c]
                cost += r * r
            pv = v
            out[O_HB, base + t] = hb_max * v * v * v
            out[O_MEL, base + t] = mel_max * u * u * u
            out[O_WD, base + t] = wd
            out[O_WS, base + t] = ws
            out[O_RES, base + t] = math.sqrt(cost / 6.0)
            out[O_SIG_HB, base + t] = 3.0 * hb_max * v * v * noise * math.sqrt(var_v)
            out[O_SIG_MEL, base + t] = nan
            out[O_U, base + t] = u
            out[O_V, base + t] = v
            status[base + t] = STATUS_RANGE if edge else STATUS_OK
