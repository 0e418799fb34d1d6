"""Subpixel disparity refinement: iterative warping and a locally affine, multi-channel
Lucas–Kanade step along the epipolar line.

Integer matching with parabolic interpolation is biased toward whole pixels ("pixel locking",
Shimizu & Okutomi 2005, IJCV 63:207). Here the right view is resampled at the current disparity
of *every* pixel (bicubic), and the remaining shift is solved in a Gaussian window by a
Gauss–Newton step of the brightness-constancy equation along x (Lucas & Kanade 1981), repeated a
few times. Within the window the shift is modelled as *affine* in the image position
(δ(q) = θ₀ + θ₁·Δx + θ₂·Δy: the motion model of Baker & Matthews 2004, "Lucas-Kanade 20 years
on", restricted to the epipolar direction), so a window may be wide — which the camcorders' noise
requires — without averaging a slanted surface's disparities into a bias.

Photometry: each channel of both views is split into a smooth part (Gaussian σ ``gain_sigma``)
and its texture (the rest); the right view's texture is scaled by the ratio of the two smooth
parts — a per-region gain that absorbs exposure, white balance, the filter's effect on a channel
and shading — and compared with the left's. Working on the texture alone (the image minus its
local mean) is the gradient-domain matching the thesis relies on (§5.6): smooth additive terms
such as a broad specular sheen cancel. Channels are summed with weights (their inverse noise
variance, relative).

The window's normal equations also give each pixel's disparity variance (the Cramér–Rao form:
residual variance × the inverse matrix's shift entry) and the texture correlation (ZNCC) of the
two views at the result.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np

__all__ = ["RefineResult", "refine_disparity", "texture", "window_moments"]


def _blur(img: np.ndarray, sigma: float) -> np.ndarray:
    return cv2.GaussianBlur(img, (0, 0), sigma, borderType=cv2.BORDER_REFLECT)


def texture(image: np.ndarray, sigma: float) -> tuple[np.ndarray, np.ndarray]:
    """(texture, smooth part) of an image (H, W) float32: I − G_σ*I and G_σ*I."""
    img = np.ascontiguousarray(image, dtype=np.float32)
    smooth = _blur(img, sigma)
    return img - smooth, smooth


@lru_cache(maxsize=16)
def _kernels(sigma: float) -> dict[int, np.ndarray]:
    """1-D kernels u^a·g(u) (a = 0, 1, 2) of a unit-sum Gaussian of σ px, as (n, 1) float32."""
    r = int(np.ceil(3.0 * sigma))
    u = np.arange(-r, r + 1, dtype=np.float64)
    g = np.exp(-0.5 * (u / sigma) ** 2)
    g /= g.sum()
    # filter2D correlates: the kernel entry at offset +u multiplies f(x + u), i.e. (q − p) = u
    return {a: (u ** a * g).astype(np.float32).reshape(-1, 1) for a in (0, 1, 2)}


def window_moments(f: np.ndarray, sigma: float, orders) -> dict[tuple[int, int], np.ndarray]:
    """Gaussian-windowed moments Σ_q G(q − p)·f(q)·Δx^a·Δy^b (H, W) for each (a, b) in ``orders``."""
    k = _kernels(float(sigma))
    src = np.ascontiguousarray(f, dtype=np.float32)
    return {(a, b): cv2.sepFilter2D(src, cv2.CV_32F, k[a], k[b], borderType=cv2.BORDER_REFLECT)
            for a, b in orders}


@dataclass
class RefineResult:
    """``disparity`` (H, W) float32 px (NaN where not refined), ``sigma`` (H, W) px the estimated
    standard deviation of the disparity (inf where none), ``zncc`` (H, W) the windowed texture
    correlation of the two views at the result."""

    disparity: np.ndarray
    sigma: np.ndarray
    zncc: np.ndarray


_A_ORDERS = ((0, 0), (1, 0), (0, 1), (2, 0), (1, 1), (0, 2))
_B_ORDERS = ((0, 0), (1, 0), (0, 1))


def _solve3(a: dict, b: dict, ridge: float) -> tuple[np.ndarray, np.ndarray]:
    """Per-pixel solution θ₀ of the 3 × 3 affine normal equations, and [A⁻¹]₀₀."""
    a00 = a[(0, 0)] + ridge
    a01, a02 = a[(1, 0)], a[(0, 1)]
    a11 = a[(2, 0)] + ridge
    a12 = a[(1, 1)]
    a22 = a[(0, 2)] + ridge
    b0, b1, b2 = b[(0, 0)], b[(1, 0)], b[(0, 1)]
    # cofactors of the symmetric matrix
    c00 = a11 * a22 - a12 * a12
    c01 = a02 * a12 - a01 * a22
    c02 = a01 * a12 - a02 * a11
    det = a00 * c00 + a01 * c01 + a02 * c02
    det = np.where(np.abs(det) > 1e-30, det, 1e-30)
    theta0 = (c00 * b0 + c01 * b1 + c02 * b2) / det
    return theta0, c00 / det


def refine_disparity(left: np.ndarray, right: np.ndarray, disparity: np.ndarray, *, window: float = 4.0,
                     gain_sigma: float = 6.0, weights=None, iterations: int = 5, affine: bool = True,
                     max_step: float = 0.5, max_total: float = 1.5) -> RefineResult:
    """Refine a rectified-left disparity map (see the module docstring).

    ``left``, ``right`` (C, H, W) or (H, W) float32 matching channels; ``disparity`` (H, W)
    float32 px (``x_right = x − d``; NaN = none); ``window`` the Gaussian σ (px) of the LK
    window; ``gain_sigma`` the σ of the smooth part; ``weights`` (C,) per-channel weights
    (default equal). Each iteration moves a pixel by at most ``max_step`` px; a pixel that drifts
    more than ``max_total`` px from its start is dropped (no consistent minimum nearby).
    """
    L = np.asarray(left, dtype=np.float32)
    R = np.asarray(right, dtype=np.float32)
    if L.ndim == 2:
        L, R = L[None], R[None]
    n_ch, h, w = L.shape
    wts = np.ones(n_ch, np.float32) if weights is None else np.asarray(weights, np.float32)
    tex_l = [texture(L[c], gain_sigma) for c in range(n_ch)]
    d0 = np.asarray(disparity, dtype=np.float32)
    ok = np.isfinite(d0)
    d = np.where(ok, d0, 0.0).astype(np.float32)
    xs = np.arange(w, dtype=np.float32)[None, :].repeat(h, 0)
    ys = np.arange(h, dtype=np.float32)[:, None].repeat(w, 1)
    a_orders = _A_ORDERS if affine else ((0, 0),)
    b_orders = _B_ORDERS if affine else ((0, 0),)

    def residuals(d):
        out = []
        for c in range(n_ch):
            warped = cv2.remap(R[c], xs - d, ys, cv2.INTER_CUBIC, borderMode=cv2.BORDER_REPLICATE)
            tw, sw = texture(warped, gain_sigma)
            tl, sl = tex_l[c]
            gain = sl / np.maximum(sw, 1e-6)
            tw = tw * gain
            gx = cv2.Sobel(tw, cv2.CV_32F, 1, 0, ksize=1, scale=0.5)  # central difference
            out.append((tl - tw, gx, tl, tw))
        return out

    for _ in range(max(int(iterations), 1)):
        A = {o: 0.0 for o in a_orders}
        B = {o: 0.0 for o in b_orders}
        for c, (e, gx, _, _) in enumerate(residuals(d)):
            ma = window_moments(gx * gx, window, a_orders)
            mb = window_moments(gx * e, window, b_orders)
            for o in a_orders:
                A[o] = A[o] + wts[c] * ma[o]
            for o in b_orders:
                B[o] = B[o] + wts[c] * mb[o]
        ridge = 1e-9 + 1e-6 * float(np.median(A[(0, 0)][ok])) if ok.any() else 1e-9
        if affine:
            theta, _ = _solve3(A, B, ridge)
        else:
            theta = B[(0, 0)] / (A[(0, 0)] + ridge)
        step = np.clip(-theta, -max_step, max_step)
        d = d + np.where(ok, step, 0.0).astype(np.float32)
    # statistics at the result
    A = {o: 0.0 for o in a_orders}
    e2 = ll = rr = lr = 0.0
    wsum = float(wts.sum())
    for c, (e, gx, tl, tw) in enumerate(residuals(d)):
        ma = window_moments(gx * gx, window, a_orders)
        for o in a_orders:
            A[o] = A[o] + wts[c] * ma[o]
        m = [window_moments(x, window, ((0, 0),))[(0, 0)] for x in (e * e, tl * tl, tw * tw, tl * tw)]
        e2, ll, rr, lr = e2 + wts[c] * m[0], ll + wts[c] * m[1], rr + wts[c] * m[2], lr + wts[c] * m[3]
    if affine:
        _, inv00 = _solve3(A, {o: A[(0, 0)] * 0 for o in _B_ORDERS}, 1e-12)
    else:
        inv00 = 1.0 / np.maximum(A[(0, 0)], 1e-12)
    # the window's moments are means (unit-sum kernel): the information is n_eff times larger
    n_eff = 4.0 * np.pi * window * window
    var = (e2 / wsum) * np.maximum(inv00, 0.0) * wsum / n_eff
    sigma = np.sqrt(var).astype(np.float32)
    zncc = (lr / np.sqrt(np.maximum(ll * rr, 1e-20))).astype(np.float32)
    drift = np.abs(d - np.where(ok, d0, 0.0))
    keep = ok & (drift <= max_total) & np.isfinite(sigma)
    return RefineResult(np.where(keep, d, np.nan).astype(np.float32), np.where(keep, sigma, np.inf).astype(np.float32),
                        zncc)
