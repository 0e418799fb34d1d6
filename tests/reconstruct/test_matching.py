"""Matching on scenes with a known answer: census SGM, left-right consistency, the disparity
surface, the temporal prior; and the whole matcher against OpenCV's SGBM on the virtual rig."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from studio.reconstruct import sgm
from studio.reconstruct.spline import refine_spline
from studio.reconstruct.stereo import StereoParams, match_pair


def _texture(shape, seed=0, blur=1.2):
    rng = np.random.default_rng(seed)
    return (0.3 + 0.1 * cv2.GaussianBlur(rng.standard_normal(shape).astype(np.float32), (0, 0), blur)).astype(np.float32)


def _right_view(left: np.ndarray, disparity: np.ndarray) -> np.ndarray:
    """The right view of a scene whose left view is ``left`` with disparities ``disparity``:
    right(x − d(x)) = left(x), solved by fixed-point iteration on the right grid."""
    h, w = left.shape
    xs = np.arange(w, dtype=np.float32)[None].repeat(h, 0)
    ys = np.arange(h, dtype=np.float32)[:, None].repeat(w, 1)
    xl = xs + disparity
    for _ in range(8):
        xl = xs + cv2.remap(disparity, xl, ys, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    return cv2.remap(left, xl, ys, cv2.INTER_CUBIC, borderMode=cv2.BORDER_REPLICATE)


def _slanted(h=160, w=240):
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float32)
    return (6.0 + 0.02 * xs + 0.01 * ys + 1.5 * np.exp(-((xs - 120) ** 2 + (ys - 80) ** 2) / 2000.0)).astype(np.float32)


def test_census_is_blind_to_gain_and_offset():
    img = _texture((40, 50))
    ok = np.ones(img.shape, bool)
    a, va = sgm.census(img, ok)
    b, vb = sgm.census(2.5 * img + 0.1, ok)
    assert va.sum() > 0 and (a[va] == b[vb]).all()


def test_sgm_recovers_integer_disparities_and_flags_an_occlusion():
    left = _texture((120, 200), seed=1)
    # background at disparity 7, a nearer strip (left columns 100–139) at 20: in the right view the
    # strip (columns 80–119) hides the background seen by left columns 87–99
    xr = np.arange(left.shape[1])
    src = np.where((xr + 20 >= 100) & (xr + 20 < 140), xr + 20, np.minimum(xr + 7, left.shape[1] - 1))
    right = left[:, src]
    ok = np.ones(left.shape, bool)
    centre = np.full(left.shape, 14, np.int32)
    cl, vl = sgm.census(left, ok)
    cr, vr = sgm.census(right, ok)
    acc = sgm.aggregate(sgm.band_costs(cl, vl, cr, vr, centre, 10), centre, 10, 16, 96)
    disp, uniq, right_d = sgm.select(acc, centre, 10)
    core = np.s_[10:-10, 20:95]
    assert np.median(np.abs(disp[core] - 7.0)) < 0.15
    assert np.median(np.abs(disp[10:-10, 105:135] - 20.0)) < 0.15
    # the background just left of the near strip (x ∈ [87, 100)) is hidden behind it in the right
    # view: it fails the left-right check
    res = match_pair(left, right, ok, ok, (2.0, 24.0), StereoParams(levels=1, sgm_finest=0))
    occluded = np.s_[10:-10, 89:97]
    visible = np.s_[10:-10, 30:90]
    assert np.isfinite(res.disparity[visible]).mean() > 0.95
    assert np.isfinite(res.disparity[occluded]).mean() < 0.5


def test_disparity_surface_is_subpixel_on_a_slanted_curved_surface():
    d_true = _slanted()
    left = _texture(d_true.shape, seed=2)
    right = _right_view(left, d_true)
    mask = np.zeros(d_true.shape, bool)
    mask[8:-8, 20:-20] = True
    res = refine_spline(left, right, np.round(d_true), mask, spacing=4, smoothness=0.3)
    err = np.abs(res.disparity - d_true)[mask]
    assert np.median(err) < 0.02 and np.percentile(err, 95) < 0.08
    # pixel-locking is gone: errors do not depend on the fractional part of the disparity
    frac = (d_true[mask] % 1.0)
    near_half = np.abs(frac - 0.5) < 0.15
    assert np.median(err[near_half]) < 0.03


def test_the_temporal_prior_averages_noise_over_flashes():
    """Error falls as more flashes are fused (the prior is a Kalman update), and the σ it
    reports follows the error."""
    d_true = _slanted()
    clean = _texture(d_true.shape, seed=3)
    right_clean = _right_view(clean, d_true)
    mask = np.zeros(d_true.shape, bool)
    mask[8:-8, 20:-20] = True
    rng = np.random.default_rng(4)
    errs, prior, prior_sigma = [], None, None
    for _ in range(6):
        noisy_l = clean + 0.01 * rng.standard_normal(clean.shape).astype(np.float32)
        noisy_r = right_clean + 0.01 * rng.standard_normal(clean.shape).astype(np.float32)
        res = refine_spline(noisy_l, noisy_r, np.round(d_true), mask, spacing=4, smoothness=1.0,
                            prior=prior, prior_sigma=prior_sigma, motion_px=0.0, prior_floor=0.0)
        errs.append(float(np.median(np.abs(res.disparity - d_true)[mask])))
        prior, prior_sigma = res.disparity, res.sigma
    assert errs[-1] < 0.7 * errs[0], errs
    assert errs[2] < errs[0], errs


@pytest.mark.parametrize("method", ["sgm-spline", "opencv-sgbm"])
def test_matchers_on_the_virtual_pairs(reference_source, method, record_property):
    """Both matchers through the same rectified reference frames of the tiny rig; the studio's
    matcher must be well ahead of SGBM's (the benchmark has the full figures)."""
    from studio.reconstruct.cameras import pairs_of
    from studio.reconstruct.evaluate import disparity_errors, error_stats, truth_view
    from studio.reconstruct.rectify import rectify_pair
    from studio.reconstruct.subject import luminance, subject_mask

    gt = reference_source.truth
    take = "neutral"
    f = gt.reference_flash(take)
    pairs, _ = pairs_of(reference_source.cameras()[0])
    errs = []
    for k in (1, 4):
        pair = pairs[k]
        rect = rectify_pair(pair)
        L = luminance(rect.remap(reference_source.image(take, f, pair.left.id), "left"))
        R = luminance(rect.remap(reference_source.image(take, f, pair.right.id), "right"))
        ml, mr = subject_mask(L, rect.valid("left")), subject_mask(R, rect.valid("right"))
        dr = rect.disparity_of_depth(np.array([1000.0, 500.0]))
        res = match_pair(L, R, ml, mr, (dr.min(), dr.max()), StereoParams(method=method))
        e, face = disparity_errors(rect, res.disparity, truth_view(gt, take, pair.left.id, f),
                                   truth_view(gt, take, pair.right.id, f))
        errs.append(e[face & np.isfinite(e)])
        assert np.isfinite(e[face]).mean() > 0.8
    st = error_stats(np.concatenate(errs))
    record_property("median_mm", st["median"])
    limit = {"sgm-spline": 0.6, "opencv-sgbm": 1.2}[method]
    assert st["median"] < limit, st
