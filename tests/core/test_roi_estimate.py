"""Joint ROI estimates (studio.core.roi_estimate): consistent as texels are added, honest σ."""

import numpy as np
import pytest

from studio.core.roi_estimate import roi_pixels, solve_roi
from studio.core.semisynthetic import track_blood_change


def _roi(model, rng, n, melanin=0.05, hemoglobin=0.008, noise=0.0015):
    wd = rng.uniform(0.7, 1.0, n)
    ws = rng.uniform(0.0, 0.2, n)
    px = model.render_lut(melanin, hemoglobin, wd, ws).astype(float)
    return px + noise * rng.standard_normal(px.shape)


def test_joint_estimate_on_model_pixels_is_unbiased_and_its_sigma_matches_the_scatter(pair_model):
    rng = np.random.default_rng(3)
    est = [solve_roi(_roi(pair_model, rng, 100), pair_model, noise=0.0015) for _ in range(60)]
    hb = np.array([e.hemoglobin[0] for e in est])
    sig = np.array([e.hemoglobin_sigma[0] for e in est])
    assert abs(hb.mean() / 0.008 - 1.0) < 3 * hb.std() / 0.008 / np.sqrt(hb.size) + 2e-3
    assert 0.7 < hb.std() / np.median(sig) < 1.4  # the reported σ is the scatter over noise draws
    coverage = np.mean(np.abs(hb - 0.008) <= sig)
    assert 0.5 < coverage < 0.85
    assert all(0.8 < e.birge < 1.25 for e in est)  # residual ≈ the stated noise
    mel = np.array([e.melanin for e in est])
    assert abs(np.median(mel) / 0.05 - 1.0) < 0.02


def test_joint_error_falls_with_roi_size_on_model_pixels(pair_model):
    rng = np.random.default_rng(4)
    rms = []
    for n in (25, 100, 400):
        hb = [solve_roi(_roi(pair_model, rng, n), pair_model).hemoglobin[0] for _ in range(25)]
        rms.append(np.sqrt(np.mean((np.array(hb) / 0.008 - 1.0) ** 2)))
    assert rms[0] > 1.4 * rms[1] > 1.4 * 1.4 * rms[2]  # ~1/√N: halves per 4× texels


def test_temporal_frames_share_the_held_melanin_and_report_the_change_with_sigma(pair_model):
    rng = np.random.default_rng(5)
    before, after = _roi(pair_model, rng, 200), _roi(pair_model, rng, 200, hemoglobin=0.012)
    neutral = solve_roi(before, pair_model)
    both = solve_roi([roi_pixels(before), roi_pixels(after)], pair_model, melanin=neutral.melanin,
                     melanin_sigma=neutral.melanin_sigma, mismatch_floor=0.0)  # model pixels: exact
    assert both.mode == "temporal" and both.melanin == neutral.melanin
    k, sigma = both.change(1, 0)
    assert abs(k - 0.5) < 3 * sigma and 0 < sigma < 0.1
    shared = solve_roi([before, after], pair_model, mismatch_floor=0.0)  # melanin from both frames
    assert abs(shared.change(1, 0)[0] - 0.5) < 3 * shared.change(1, 0)[1]
    assert shared.texels.tolist() == [200, 200] and shared.hemoglobin.shape == (2,)


def test_masked_texels_are_left_out_and_counted_and_empty_rois_are_refused(pair_model):
    rng = np.random.default_rng(6)
    px = _roi(pair_model, rng, 50)
    px[0, 2] = np.nan
    px[1, 0] = -0.1
    px[2, 3] = 5.0
    r = roi_pixels(px, saturation=1.0)
    assert r.texels == 47 and r.excluded == {"NaN/inf": 1, "zero/negative": 1, "saturated": 1}
    with pytest.raises(ValueError, match="no usable texels"):
        solve_roi(roi_pixels(np.full((4, 6), np.nan)), pair_model)
    with pytest.raises(ValueError, match="6 channels"):
        roi_pixels(np.ones((4, 5)))


@pytest.mark.realdata
def test_joint_roi_error_falls_toward_the_noise_free_floor_on_held_out_real_spectra(xiao_spectra, pair_model):
    """Issue 12 item 1 on held-out Xiao spectra (odd rows; tuning uses even rows): +50 % blood,
    specular 0-0.2, at two noise levels the joint estimate's distance from its noise-free result
    falls 25 → 100 → 400 texels, and at 100 texels it beats the mean of per-texel solutions."""
    spectra = xiao_spectra[1::2][::60]
    keys = ("temporal_joint",)  # the inspector's estimator (shared melanin: the time-curve tests)
    excess = {}
    for roi in (25, 100, 400):
        for seed in (0, 1):  # two draws pooled: a median over few spectra is itself noisy
            kw = dict(roi=roi, joint=keys, per_texel=False, seed=seed)
            floor = track_blood_change(spectra, pair_model, 0.5, noise=0.0, **kw)
            for noise in (0.005, 0.01):
                r = track_blood_change(spectra, pair_model, 0.5, noise=noise, **kw)
                for key in keys:
                    excess.setdefault((noise, roi, key), []).append(np.abs(r.estimates[key] - floor.estimates[key]))
    excess = {k: float(np.median(v)) for k, v in excess.items()}
    print("\nmedian |k̂ − k̂(noise-free)|:", {k: round(v, 4) for k, v in excess.items()})
    for noise in (0.005, 0.01):
        for key in keys:
            e25, e100, e400 = (excess[noise, n, key] for n in (25, 100, 400))
            assert e25 > e100 > e400 and e400 < 0.5 * e25
    both = track_blood_change(spectra, pair_model, 0.5, roi=100, noise=0.01, joint=("temporal_joint",))
    assert both.median_error["temporal_joint"] < 0.6 * both.median_error["temporal"]
