"""Subpixel disparity as a smooth surface: a bilinear spline on a coarse grid fitted to all pixels.

A face is smooth at the scale of a few millimetres, and camcorder footage is noisy at the scale of
a few pixels (sensor noise after H.264, whose error is strongly correlated over neighbouring
pixels). Estimating each pixel's disparity from its own window (Lucas–Kanade) either uses small
windows and is noisy, or large windows and drifts where the texture is weak. Here the disparity
field is one surface, ``d(p) = Σ_k B_k(p)·c_k``, bilinear between nodes ``spacing`` px apart, and
its node values are the least-squares solution of

    Σ_p Σ_ch  w_ch·ρ(e_ch(p) + g_ch(p)·δ(p))²  +  λ·‖D₂(c + δc)‖²

— the brightness constancy of every pixel's texture (:func:`texture`), linearised around the
current disparity (``e`` the left texture minus the right one resampled at the disparity and
scaled by the ratio of the two views' smooth parts, ``g`` its x-derivative), plus a penalty on the second differences of
the node values along x and y (a thin-plate-like prior: planes and slanted surfaces cost nothing,
only bending does). Gauss–Newton steps with iteratively reweighted residuals (Huber) for what
does not fit (a highlight in one view, an occluded strip). This is the variational formulation of
stereo refinement (e.g. Horn & Schunck 1981's optical flow restricted to the epipolar line,
with the second-order regulariser of Trobin et al. 2008, "An unbiased second-order prior for
high-accuracy motion estimation", DAGM) on a coarse basis so that a sparse direct solve is cheap.

The posterior standard deviation of each pixel's disparity is estimated from the data's
information at the nodes around it (the diagonal of ``Bᵀ·diag(Σ w g²)·B``) and the residual
variance — the confidence used downstream.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import cg, spsolve


__all__ = ["SplineResult", "refine_spline", "sample", "texture"]


@dataclass
class SplineResult:
    """``disparity`` (H, W) float32 px (NaN outside the fitted pixels); ``sigma`` (H, W) px the
    estimated standard deviation; ``residual`` (H, W) the final weighted texture residual
    (RMS over channels, image units); ``inlier`` (H, W) float32 the final robust weight in [0, 1]."""

    disparity: np.ndarray
    sigma: np.ndarray
    residual: np.ndarray
    inlier: np.ndarray


def texture(image: np.ndarray, sigma: float) -> tuple[np.ndarray, np.ndarray]:
    """(texture, smooth part) of an image (H, W) float32: I − G_σ*I and G_σ*I (Gaussian σ px).

    Matching the texture alone — the image minus its local mean — is the gradient-domain
    matching the thesis relies on (§5.6): gain, offset and smooth shading differences between the
    clear and the filtered view, and a broad specular sheen, cancel. The smooth part gives the
    per-region gain between the views.
    """
    img = np.ascontiguousarray(image, dtype=np.float32)
    smooth = cv2.GaussianBlur(img, (0, 0), sigma, borderType=cv2.BORDER_REFLECT)
    return img - smooth, smooth


def _basis(mask: np.ndarray, spacing: int):
    """Bilinear basis of the pixels in ``mask`` on a node grid ``spacing`` px apart.

    Returns (B (n_pix, n_nodes) CSR, pixel (ys, xs), node grid shape, node index map (gh, gw) int,
    -1 = inactive).
    """
    ys, xs = np.nonzero(mask)
    y0, x0 = ys.min(), xs.min()
    gy = (ys - y0) / spacing
    gx = (xs - x0) / spacing
    iy, ix = np.floor(gy).astype(np.int64), np.floor(gx).astype(np.int64)
    fy, fx = gy - iy, gx - ix
    gh, gw = int(iy.max()) + 2, int(ix.max()) + 2
    corners = [(iy, ix, (1 - fy) * (1 - fx)), (iy, ix + 1, (1 - fy) * fx),
               (iy + 1, ix, fy * (1 - fx)), (iy + 1, ix + 1, fy * fx)]
    flat = np.concatenate([cy * gw + cx for cy, cx, _ in corners])
    active = np.unique(flat)
    index = np.full(gh * gw, -1, np.int64)
    index[active] = np.arange(active.size)
    rows = np.tile(np.arange(ys.size), 4)
    vals = np.concatenate([w for _, _, w in corners])
    B = sp.csr_matrix((vals, (rows, index[flat])), shape=(ys.size, active.size))
    return B, (ys, xs), (gh, gw), index.reshape(gh, gw), (y0, x0)


def _second_differences(index: np.ndarray) -> sp.csr_matrix:
    """Rows (c[k−1] − 2c[k] + c[k+1]) for every three consecutive active nodes along x and y."""
    rows, cols, vals = [], [], []
    r = 0
    gh, gw = index.shape
    for a, b, c in (((slice(None), slice(0, gw - 2)), (slice(None), slice(1, gw - 1)), (slice(None), slice(2, gw))),
                    ((slice(0, gh - 2), slice(None)), (slice(1, gh - 1), slice(None)), (slice(2, gh), slice(None)))):
        ia, ib, ic = index[a].ravel(), index[b].ravel(), index[c].ravel()
        ok = (ia >= 0) & (ib >= 0) & (ic >= 0)
        n = int(ok.sum())
        ids = np.arange(r, r + n)
        rows += [ids, ids, ids]
        cols += [ia[ok], ib[ok], ic[ok]]
        vals += [np.ones(n), -2.0 * np.ones(n), np.ones(n)]
        r += n
    n_nodes = int(index.max()) + 1
    return sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(r, n_nodes))


def _solve(M: sp.spmatrix, rhs: np.ndarray) -> np.ndarray:
    """Solve the SPD system M·x = rhs: Jacobi-preconditioned conjugate gradients (the data term
    makes it well conditioned: tens of iterations), SuperLU if CG does not converge."""
    d = M.diagonal()
    pre = sp.diags(1.0 / np.where(d > 0, d, 1.0))
    x, info = cg(M, rhs, rtol=1e-6, maxiter=400, M=pre)
    if info != 0:
        x = spsolve(M.tocsc(), rhs, permc_spec="MMD_AT_PLUS_A")
    return x


def sample(image: np.ndarray, x: np.ndarray, y: np.ndarray, interpolation: int = cv2.INTER_CUBIC) -> np.ndarray:
    """Samples (N,) of an image (H, W) float32 at points (x, y) (N,) px (edge values outside)."""
    n = x.size
    cols = 1024
    rows = max(1, -(-n // cols))
    mx = np.zeros(rows * cols, np.float32)
    my = np.zeros(rows * cols, np.float32)
    mx[:n], my[:n] = x, y
    out = cv2.remap(np.ascontiguousarray(image, dtype=np.float32), mx.reshape(rows, cols), my.reshape(rows, cols),
                    interpolation, borderMode=cv2.BORDER_REPLICATE)
    return out.ravel()[:n]


def refine_spline(left: np.ndarray, right: np.ndarray, disparity: np.ndarray, mask: np.ndarray, *,
                  spacing: int = 4, smoothness: float = 1.0, gain_sigma: float = 2.0, weights=None,
                  iterations: int = 8, huber: float = 2.0, max_step: float = 1.0, start_smoothness: float = 0.05,
                  start_huber: float = 0.5, prior: np.ndarray | None = None, prior_sigma: np.ndarray | None = None,
                  motion_px: float = 1.0, prior_floor: float = 0.05, sigma_scale: float = 1.0) -> SplineResult:
    """Fit the disparity surface (see the module docstring).

    ``left``, ``right`` (C, H, W) or (H, W) float32 rectified matching channels; ``disparity``
    (H, W) px the start (NaN = none: filled from the nearest start value); ``mask`` (H, W) bool the
    pixels to fit (the subject in the left view); ``spacing`` px between nodes; ``smoothness`` λ
    relative to the data's typical information per node; ``huber`` the robust threshold in
    multiples of the residual's median absolute deviation; ``start_smoothness`` and
    ``start_huber`` (px) those of the robust smooth fit of the start disparities.

    ``prior`` (H, W) px (NaN = none) and ``prior_sigma`` (H, W) px: the previous flash's surface
    and its standard deviation, a Gaussian prior on this one (a Kalman update, Kalman 1960, with a
    random-walk motion model): its variance is widened by ``prior_floor``² and by the change an
    image motion of ``motion_px`` makes on the prior's slope, and ignored (Huber) where the new
    surface moved more than 3σ from it. ``sigma_scale`` calibrates the returned σ (measured on
    training data: see docs/reconstruction.md).
    """
    from studio.reconstruct.stereo import fill_nearest

    L = np.asarray(left, dtype=np.float32)
    R = np.asarray(right, dtype=np.float32)
    if L.ndim == 2:
        L, R = L[None], R[None]
    n_ch, h, w = L.shape
    wts = np.ones(n_ch, np.float32) if weights is None else np.asarray(weights, np.float32)
    mask = np.asarray(mask, bool)
    nan = np.full((h, w), np.nan, np.float32)
    if mask.sum() < 16:
        return SplineResult(nan, np.full((h, w), np.inf, np.float32), nan, np.zeros((h, w), np.float32))
    B, (ys, xs), _, index, _ = _basis(mask, int(spacing))
    D = _second_differences(index)
    S = (D.T @ D).tocsr()
    Bt = B.T.tocsr()
    # start: the nodes' least-squares fit to the start disparities (holes filled)
    d0 = np.asarray(disparity, np.float32)
    ok0 = np.isfinite(d0)
    if not ok0.any():
        raise ValueError("refine_spline needs a start disparity somewhere in the mask")
    start = fill_nearest(np.where(ok0, d0, 0.0), ok0)[ys, xs].astype(np.float64)
    # robust (IRLS, Huber at ``start_huber`` px) smooth fit of the start: isolated wrong integer
    # matches must not drag the surface into a wrong basin
    wstart = np.ones(ys.size)
    lam0 = float(start_smoothness) * spacing * spacing
    for _ in range(3):
        c = _solve((Bt @ sp.diags(wstart) @ B + lam0 * S).tocsr(), Bt @ (wstart * start))
        r0 = np.abs(B @ c - start)
        wstart = np.where(r0 <= start_huber, 1.0, start_huber / np.maximum(r0, 1e-9))
    tex_l = [texture(L[k], gain_sigma) for k in range(n_ch)]
    tex_r = []
    for k in range(n_ch):
        tr, sr = texture(R[k], gain_sigma)
        tex_r.append((tr, sr, cv2.Sobel(tr, cv2.CV_32F, 1, 0, ksize=1, scale=0.5)))
    xf, yf = xs.astype(np.float32), ys.astype(np.float32)
    robust = np.ones(ys.size)
    lam = None

    def linearise(dpix):
        """Per channel (residual e, derivative g) at the fitted pixels for disparities ``dpix``."""
        mx = xf - dpix.astype(np.float32)
        out = []
        for k in range(n_ch):
            # the right view's texture, smooth part and x-derivative, sampled at the matches
            tr, sr, gxr = tex_r[k]
            t_at = sample(tr, mx, yf)
            s_at = sample(sr, mx, yf, cv2.INTER_LINEAR)
            g_at = sample(gxr, mx, yf)
            tl, sl = tex_l[k]
            gain = sl[ys, xs] / np.maximum(s_at, 1e-6)
            e = tl[ys, xs] - gain * t_at
            # x_right = x − d: de/dd = −gain·∂/∂d t_r(x − d) = +gain·∂t_r/∂x. (The symmetric form,
            # the mean of both views' gradients, was measured worse on camcorder footage:
            # 0.88 vs 0.77 mm median on a demo pair.)
            out.append((e.astype(np.float64), (gain * g_at).astype(np.float64)))
        return out

    # the temporal prior, per pixel: the previous flash's disparity with its variance, widened by
    # what the motion between flashes can change (an image shift of ``motion_px`` on the prior's slope)
    wprior = np.zeros(ys.size)
    dprior = np.zeros(ys.size)
    var_prior = np.full(ys.size, np.inf)
    if prior is not None:
        pr = np.asarray(prior, np.float32)
        okp = np.isfinite(pr)
        if okp.any():
            pf = fill_nearest(np.where(okp, pr, 0.0), okp)
            slope = np.hypot(cv2.Sobel(pf, cv2.CV_32F, 1, 0, ksize=3, scale=0.125),
                             cv2.Sobel(pf, cv2.CV_32F, 0, 1, ksize=3, scale=0.125))
            ps = np.full((h, w), 1.0, np.float32) if prior_sigma is None else np.asarray(prior_sigma, np.float32)
            var = ps ** 2 + prior_floor ** 2 + (slope * motion_px) ** 2
            inside = okp[ys, xs] & np.isfinite(var[ys, xs])
            dprior = np.where(inside, pf[ys, xs], 0.0).astype(np.float64)
            var_prior = np.where(inside, var[ys, xs], np.inf).astype(np.float64)
            # the prior was itself a surface of one value per node: one node's worth per node, not per pixel
            wprior = np.where(inside, 1.0 / (var_prior * spacing * spacing), 0.0)
    sigma_e2 = None
    rob_prior = np.ones(ys.size)
    for it in range(max(int(iterations), 1)):
        dpix = B @ c
        lin = linearise(dpix)
        res2 = sum(wts[k] * e * e for k, (e, _) in enumerate(lin)) / wts.sum()
        if sigma_e2 is None:  # the texture residual's variance: data term in units of its noise
            sigma_e2 = float(np.median(res2)) + 1e-12
        if it > 0:  # IRLS (Huber) on the channel-summed residual
            mad = np.median(np.sqrt(res2)) * 1.4826 + 1e-12
            rr = np.sqrt(res2) / (huber * mad)
            robust = np.where(rr <= 1.0, 1.0, 1.0 / np.maximum(rr, 1e-12))
            # …and on the prior's innovation: a disparity that moved more than 3σ ignores it
            ri = np.abs(dpix - dprior) / (3.0 * np.sqrt(var_prior))
            rob_prior = np.where(ri <= 1.0, 1.0, 1.0 / np.maximum(ri, 1e-12))
        info = sum(wts[k] * g * g for k, (_, g) in enumerate(lin)) * robust / sigma_e2
        grad = sum(wts[k] * g * e for k, (e, g) in enumerate(lin)) * robust / sigma_e2
        A = (Bt @ sp.diags(info) @ B).tocsr()
        if lam is None:
            diag = A.diagonal()
            lam = float(smoothness) * float(np.median(diag[diag > 0])) if (diag > 0).any() else float(smoothness)
        wp = wprior * rob_prior
        M = (A + lam * S + Bt @ sp.diags(wp) @ B).tocsr()
        rhs = -(Bt @ grad) - lam * (S @ c) + Bt @ (wp * (dprior - dpix))
        delta = _solve(M, rhs)
        delta = np.clip(delta, -max_step, max_step)
        c = c + delta
        if np.max(np.abs(delta)) < 1e-3:
            break
    dpix = B @ c
    lin = linearise(dpix)
    res2 = sum(wts[k] * e * e for k, (e, _) in enumerate(lin)) / wts.sum()
    info = sum(wts[k] * g * g for k, (_, g) in enumerate(lin)) * robust / sigma_e2
    A_diag = (Bt @ sp.diags(info + wprior * rob_prior) @ B).diagonal()
    # a pixel's precision: its nodes' information from the data and the prior, and a share of the
    # smoothness prior's (a node's neighbours inform it)
    node_var = 1.0 / np.maximum(A_diag + lam * S.diagonal() * 0.25, 1e-12)
    pix_var = np.asarray(B.multiply(B) @ node_var).ravel() * sigma_scale ** 2
    out_d, out_s, out_r, out_w = nan.copy(), np.full((h, w), np.inf, np.float32), nan.copy(), np.zeros((h, w), np.float32)
    out_d[ys, xs] = dpix
    out_s[ys, xs] = np.sqrt(pix_var)
    out_r[ys, xs] = np.sqrt(res2)
    out_w[ys, xs] = robust
    return SplineResult(out_d, out_s, out_r, out_w)
