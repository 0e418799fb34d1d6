"""Dense matching of one rectified pair: coarse-to-fine census SGM, left-right consistency,
a disparity surface fitted to every pixel, a per-pixel confidence; the previous flash as a prior.

1. **Coarse to fine** (:mod:`studio.reconstruct.sgm`): at the coarsest pyramid level (¼
   resolution) every pixel searches the whole disparity range of the working volume; the next
   level (½) searches a band of ``2r + 1`` disparities around the upsampled result. Given a
   *prior* (the previous flash's disparities of the same pair, 33 ms earlier) the band is centred
   on it instead and the coarsest level is skipped.
2. **Left-right consistency**: the right view's disparities come from the same aggregated
   volume (Hirschmüller 2008, §3.4); pixels whose two disparities differ by more than
   ``lr_tolerance`` are occluded or mismatched and left out.
3. **Subpixel disparity** (:mod:`studio.reconstruct.spline`): the disparity surface fitted to all
   pixels' texture, first at half resolution, then at full; with a prior, as a Kalman update of
   the previous flash's surface.
4. **Confidence** in [0, 1]: the product of the surface's disparity standard deviation mapped
   through ``σ0² / (σ0² + σ²)``, its robust (Huber) weight — 1 where the views agree, less where
   a highlight or an occlusion breaks brightness constancy — and the SGM uniqueness margin
   (saturating at ``unique_full``).

Measured choices (docs/reconstruction.md): the matching space is the views' linear luminance
(the same as G alone or video luma within 3 %; a specular-free R−G space fails with the filter:
2.3 mm median); census beats ZNCC as the integer cost on camcorder footage.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np
from scipy import ndimage

from studio.reconstruct import sgm
from studio.reconstruct.spline import refine_spline

__all__ = ["StereoParams", "Disparity", "match_pair", "match_pair_sgbm", "fill_nearest", "to_8bit"]


@dataclass(frozen=True)
class StereoParams:
    """Parameters of :func:`match_pair` (pixels of the finest level unless noted)."""

    method: str = "sgm-spline"       # or "opencv-sgbm": the baseline, through the same pipeline

    levels: int = 3                  # pyramid levels (1 = full resolution only)
    band: int = 3                    # r: disparities searched either side of a level's centre
    prior_band: int = 4              # r around the previous flash's disparity
    prior_min_coverage: float = 0.9  # a prior covering less of the subject: the pyramid runs
    temporal_prior: bool = True      # the previous flash's surface as a Gaussian prior (Kalman)
    prior_motion_px: float = 1.0     # image motion between flashes the prior allows for (px)
    prior_floor_px: float = 0.05     # disparity change between flashes at zero slope (px)
    sigma_scale: float = 4.0         # calibration of the refinement's σ (measured, see docs)
    p1: int = 16                     # SGM penalty of a ±1 px disparity change (census bits)
    p2: int = 96                     # SGM penalty of a larger jump
    cost: str = "census"              # matching cost of the integer stage: census | zncc
    cost_window: int = 3             # census costs averaged over / ZNCC windows of (2w + 1)² pixels
    lr_tolerance: float = 1.0        # px
    min_uniqueness: float = 0.0      # drop pixels whose SGM margin is below this
    sgm_finest: int = 1              # finest pyramid level SGM runs at (0 = full resolution)
    coarse_refine: bool = True       # fit the surface at half resolution before the full one
    spline_spacing: int = 4          # px between the disparity surface's nodes
    spline_smoothness: float = 1.0   # its bending penalty relative to the data (see spline.py)
    refine_gain_sigma: float = 2.0   # σ of the smooth part (gain) of the views (px)
    refine_iterations: int = 6
    sigma0: float = 0.3              # px: disparity σ at which the confidence's first factor is ½
    unique_full: float = 0.1


@dataclass
class Disparity:
    """One pair's matching result on the rectified-left grid (H, W).

    ``disparity`` px (NaN = no match), ``confidence`` [0, 1] (0 where no match), ``sigma`` px
    (the refinement's standard deviation), ``residual`` (its texture residual), ``uniqueness`` (SGM margin), ``lr`` px
    (left-right disagreement; NaN where the right view has no candidate); ``stats`` counts per
    stage.
    """

    disparity: np.ndarray
    confidence: np.ndarray
    sigma: np.ndarray
    residual: np.ndarray
    uniqueness: np.ndarray
    lr: np.ndarray
    stats: dict = field(default_factory=dict)


def fill_nearest(values: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """``values`` with every invalid pixel replaced by its nearest valid one (Euclidean)."""
    if valid.all() or not valid.any():
        return values
    _, (iy, ix) = ndimage.distance_transform_edt(~valid, return_indices=True)
    return values[iy, ix]


def _down(img: np.ndarray) -> np.ndarray:
    return cv2.pyrDown(np.ascontiguousarray(img, dtype=np.float32))


def _down_mask(mask: np.ndarray) -> np.ndarray:
    h, w = (mask.shape[0] + 1) // 2, (mask.shape[1] + 1) // 2
    m = cv2.erode(mask.astype(np.uint8), np.ones((3, 3), np.uint8))
    return cv2.resize(m, (w, h), interpolation=cv2.INTER_NEAREST).astype(bool)


def _sgm_level(left, right, vl, vr, centre, r, p: StereoParams):
    """One SGM pass with bands ``centre ± r``: (disparity, uniqueness, lr difference)."""
    if p.cost == "census":
        cl, okl = sgm.census(left, vl)
        cr, okr = sgm.census(right, vr)
        cost = sgm.band_costs(cl, okl, cr, okr, centre, r, p.cost_window)
    elif p.cost == "zncc":
        okl = vl
        cost = sgm.band_costs_zncc(left, vl, right, vr, centre, r, p.cost_window)
    else:
        raise ValueError(f"unknown matching cost {p.cost!r} (census, zncc)")
    acc = sgm.aggregate(cost, centre, r, p.p1, p.p2)
    disp, uniq, right_d = sgm.select(acc, centre, r)
    h, w = disp.shape
    xs = np.arange(w)[None, :] - np.rint(disp).astype(np.int64)
    inside = (xs >= 0) & (xs < w)
    rd = np.take_along_axis(right_d, np.clip(xs, 0, w - 1), axis=1).astype(np.float32)
    lr = np.where(inside & (rd > sgm.NO_DISPARITY), np.abs(disp - rd), np.nan).astype(np.float32)
    good = okl & (uniq >= p.min_uniqueness) & (lr <= p.lr_tolerance)
    return np.where(good, disp, np.nan).astype(np.float32), uniq, lr


def _centres_from(disp: np.ndarray, shape: tuple[int, int], factor: float, fallback: float) -> np.ndarray:
    """Integer band centres at the finer ``shape`` from a coarser level's disparity map."""
    if not np.isfinite(disp).any():
        return np.full(shape, int(round(fallback)), np.int32)
    return np.rint(_up(disp, shape) * (factor / 2.0)).astype(np.int32)


def _up(disp: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """A coarser level's disparity (NaN holes filled from the nearest match) at the finer
    ``shape``, in fine pixels. Sampled at ``x_coarse = x_fine / 2`` — pyrDown's pixel ``i`` is the
    fine pixel ``2i`` — not with cv2.resize's half-pixel centres, which would shift a slanted
    surface's disparities by half its slope."""
    ok = np.isfinite(disp)
    filled = fill_nearest(np.where(ok, disp, 0.0), ok) if ok.any() else np.zeros_like(disp)
    h, w = shape
    mx = np.broadcast_to((np.arange(w, dtype=np.float32) / 2.0)[None, :], (h, w))
    my = np.broadcast_to((np.arange(h, dtype=np.float32) / 2.0)[:, None], (h, w))
    up = cv2.remap(filled.astype(np.float32), np.ascontiguousarray(mx), np.ascontiguousarray(my),
                   cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    return up * 2.0


def _up_nearest(a: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    return cv2.resize(a.astype(np.float32), (shape[1], shape[0]), interpolation=cv2.INTER_NEAREST)


def to_8bit(linear: np.ndarray) -> np.ndarray:
    """Linear luminance → 8-bit gamma-encoded (1/2.2, full scale at the 99.9th percentile): what
    OpenCV's StereoSGBM is made for."""
    x = np.maximum(np.asarray(linear, np.float32), 0.0)
    top = float(np.percentile(x, 99.9)) or 1.0
    return np.clip((x / top) ** (1 / 2.2) * 255.0 + 0.5, 0, 255).astype(np.uint8)


def match_pair_sgbm(left: np.ndarray, right: np.ndarray, valid_left: np.ndarray, valid_right: np.ndarray,
                    d_range: tuple[float, float], block: int = 5) -> Disparity:
    """The obvious peer: OpenCV's StereoSGBM (Hirschmüller 2008, Birchfield–Tomasi cost on 8-bit
    images, 8 paths: ``MODE_HH``), P1 = 8·block², P2 = 32·block², uniqueness 5 %, left-right
    check 1 px, speckle filter — the settings of OpenCV's stereo_match sample. Its disparities
    are 1/16 px; every match gets confidence 1 (SGBM gives none)."""
    lo = int(np.floor(d_range[0])) - 1
    nd = int(np.ceil((d_range[1] - lo + 1) / 16.0)) * 16
    sg = cv2.StereoSGBM_create(minDisparity=lo, numDisparities=nd, blockSize=block, P1=8 * block * block,
                               P2=32 * block * block, disp12MaxDiff=1, uniquenessRatio=5, speckleWindowSize=100,
                               speckleRange=2, mode=cv2.STEREO_SGBM_MODE_HH)
    d = sg.compute(to_8bit(left), to_8bit(right)).astype(np.float32) / 16.0
    ok = (d >= lo) & valid_left
    disp = np.where(ok, d, np.nan).astype(np.float32)
    h, w = disp.shape
    nan = np.full((h, w), np.nan, np.float32)
    return Disparity(disp, ok.astype(np.float32), np.where(ok, 0.3, np.inf).astype(np.float32), nan, nan, nan,
                     {"pixels": int(valid_left.sum()), "mode": "opencv-sgbm", "refined": int(ok.sum())})


def match_pair(left: np.ndarray, right: np.ndarray, valid_left: np.ndarray, valid_right: np.ndarray,
               d_range: tuple[float, float], params: StereoParams | None = None,
               prior: np.ndarray | None = None, prior_sigma: np.ndarray | None = None) -> Disparity:
    """Match two rectified matching images (H, W) float32 (see the module docstring).

    ``valid_left``/``valid_right`` (H, W) bool: pixels that may match (inside the view, on the
    subject); ``d_range`` (min, max) px the disparities of the working volume; ``prior`` (H, W)
    float32 px the previous flash's disparity (NaN = none) and ``prior_sigma`` its σ (px).
    """
    p = params or StereoParams()
    if p.method == "opencv-sgbm":
        return match_pair_sgbm(left, right, valid_left, valid_right, d_range)
    if p.method != "sgm-spline":
        raise ValueError(f"unknown stereo method {p.method!r} (sgm-spline, opencv-sgbm)")
    h, w = left.shape
    stats: dict = {"pixels": int(valid_left.sum())}
    dmin, dmax = float(d_range[0]), float(d_range[1])
    pyr = [(left, right, valid_left, valid_right)]
    for _ in range(max(p.levels, 1) - 1):
        l, r_, vl, vr = pyr[-1]
        pyr.append((_down(l), _down(r_), _down_mask(vl), _down_mask(vr)))
    n = len(pyr)
    finest = min(max(int(p.sgm_finest), 0), n - 1)
    have_prior = prior is not None and bool(np.isfinite(prior).any())
    prior_ok = np.isfinite(prior) & valid_left if have_prior else np.zeros((h, w), bool)
    prior_cover = float(prior_ok.sum() / max(int(valid_left.sum()), 1))
    stats["prior_coverage"] = prior_cover
    if prior_cover < p.prior_min_coverage:
        # the whole range at the coarsest level, then bands around each level's result
        scale = 2 ** (n - 1)
        lo, hi = int(np.floor(dmin / scale)) - 1, int(np.ceil(dmax / scale)) + 1
        l, r_, vl, vr = pyr[-1]
        centre = np.full(l.shape, (lo + hi) // 2, np.int32)
        disp, uniq, lr = _sgm_level(l, r_, vl, vr, centre, (hi - lo + 1) // 2, p)
        for level in range(n - 2, finest - 1, -1):
            l, r_, vl, vr = pyr[level]
            centre = _centres_from(disp, l.shape, 2.0, (dmin + dmax) / 2 / 2 ** level)
            disp, uniq, lr = _sgm_level(l, r_, vl, vr, centre, p.band, p)
        stats["mode"] = "pyramid"
    else:
        # a band around the previous flash's disparity at the finest SGM level
        l, r_, vl, vr = pyr[finest]
        pd = np.where(prior_ok, prior, np.nan).astype(np.float32)
        for _ in range(finest):
            pd = pd[::2, ::2] / 2.0  # pyrDown keeps the even pixels' positions: x_coarse = x / 2
        ok = np.isfinite(pd)
        centre = np.rint(fill_nearest(np.where(ok, pd, 0.0), ok)).astype(np.int32)
        disp, uniq, lr = _sgm_level(l, r_, vl, vr, centre, p.prior_band, p)
        stats["mode"] = "prior"
    stats["sgm"] = int(np.isfinite(disp).sum())
    # what SGM kept (left-right consistent, unique) at full resolution
    keep = disp
    for level in range(finest - 1, -1, -1):
        keep = _up(keep, pyr[level][0].shape)
        uniq = _up_nearest(uniq, pyr[level][0].shape)
        lr = _up_nearest(lr, pyr[level][0].shape)
    sgm_ok = np.isfinite(disp)
    for level in range(finest - 1, -1, -1):
        sgm_ok = _up_nearest(sgm_ok, pyr[level][0].shape) > 0.5
    # refinement at full resolution: one disparity surface fitted to every pixel of the subject
    start = keep if prior is None or not have_prior else np.where(prior_ok, prior, keep)
    fit = valid_left & sgm_ok
    if p.coarse_refine and finest >= 1 and not have_prior:
        # the surface first at half resolution (half the noise per pixel, the same node spacing on
        # the face): SGM's integer result is biased on a convex face (its smoothness flattens the
        # nose and the cheeks) and a full-resolution fit starting from it converges slowly
        l1, r1, v1, _ = pyr[1]
        s1 = start[::2, ::2] / 2.0
        c1 = refine_spline(l1, r1, s1, v1 & np.isfinite(s1), spacing=max(p.spline_spacing // 2, 1),
                           smoothness=p.spline_smoothness, gain_sigma=p.refine_gain_sigma / 2,
                           iterations=p.refine_iterations)
        start = np.where(fit, _up(c1.disparity, (h, w)), np.nan).astype(np.float32)
    use_prior = have_prior and p.temporal_prior
    ref = refine_spline(left, right, start, fit, spacing=p.spline_spacing, smoothness=p.spline_smoothness,
                        gain_sigma=p.refine_gain_sigma, iterations=p.refine_iterations,
                        prior=prior if use_prior else None, prior_sigma=prior_sigma if use_prior else None,
                        motion_px=p.prior_motion_px, prior_floor=p.prior_floor_px, sigma_scale=p.sigma_scale)
    d = np.where(fit, ref.disparity, np.nan).astype(np.float32)
    stats["refined"] = int(np.isfinite(d).sum())
    c_sigma = p.sigma0 ** 2 / (p.sigma0 ** 2 + ref.sigma ** 2)
    c_fit = np.clip(ref.inlier, 0.0, 1.0)
    c_uniq = np.clip(uniq / p.unique_full, 0.0, 1.0)
    conf = np.where(np.isfinite(d), c_sigma * c_fit * c_uniq, 0.0).astype(np.float32)
    return Disparity(d, conf, ref.sigma, ref.residual, uniq, lr, stats)
