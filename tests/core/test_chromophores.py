"""Per-texel inversion: accuracy on model pixels, specular robustness, temporal mode, masking,
and that the reported uncertainty is the real scatter under noise."""

import numpy as np
import pytest

from studio.core.chromophores import invert

# typical real skin (Xiao 2016 fits, 5-95 %): melanin 0.02-0.07, blood 0.002-0.018
RNG = np.random.default_rng(11)
N = 4000
MEL = np.exp(RNG.uniform(np.log(0.015), np.log(0.1), N))
HB = np.exp(RNG.uniform(np.log(0.002), np.log(0.03), N))
WD = RNG.uniform(0.5, 1.1, N)


@pytest.mark.parametrize("specular", [0.0, 0.1, 0.2, 0.3])
def test_six_mode_recovers_hemoglobin_within_1_percent_at_any_specular(pair_model, specular):
    px = pair_model.render(MEL, HB, WD, specular)
    maps = invert(px, pair_model, "six", noise=1e-4)
    rel = np.abs(maps.hemoglobin - HB) / HB
    print(f"\nspecular {specular}: six-mode median rel error {np.median(rel):.2e}, p90 {np.percentile(rel, 90):.2e}")
    assert np.median(rel) < 0.01
    assert np.percentile(rel, 75) < 0.01
    np.testing.assert_allclose(np.median(maps.specular - specular), 0, atol=1e-3)
    assert maps.counts().get("ok", 0) > 0.95 * N


def test_three_mode_is_exact_without_specular_and_biased_with_it(pair_model):
    clean = invert(pair_model.render(MEL, HB, WD, 0.0)[:, :3], pair_model, "three", noise=1e-4)
    assert np.median(np.abs(clean.hemoglobin - HB) / HB) < 0.01
    bias = {}
    for ws in (0.02, 0.05, 0.1):
        maps = invert(pair_model.render(MEL, HB, WD, ws), pair_model, "three", noise=1e-4)
        bias[ws] = float(np.median((maps.hemoglobin - HB) / HB))
    print(f"\nthree-mode median relative hemoglobin bias by specular weight: {bias}")
    assert abs(bias[0.1]) > 0.2  # the reason the thesis adds three primaries
    assert abs(bias[0.02]) < abs(bias[0.1])


def test_temporal_mode_tracks_a_blood_change_with_melanin_held(pair_model):
    ref = invert(pair_model.render(MEL, HB, WD, 0.05), pair_model, "six", noise=1e-4)
    hb2 = HB * 1.6
    frame = pair_model.render(MEL, hb2, WD * 0.9, RNG.uniform(0, 0.2, N))
    maps = invert(frame, pair_model, "temporal", reference=ref, noise=1e-4)
    assert np.median(np.abs(maps.hemoglobin - hb2) / hb2) < 0.01
    np.testing.assert_allclose(maps.melanin[ref.valid], ref.melanin[ref.valid], rtol=1e-5)
    assert np.all(np.isnan(maps.melanin_uncertainty))
    # a melanin map works as the reference too
    maps2 = invert(frame, pair_model, "temporal", reference=ref.melanin, noise=1e-4)
    assert np.median(np.abs(maps2.hemoglobin - hb2) / hb2) < 0.01


def test_reported_uncertainty_is_the_actual_scatter_under_noise(pair_model):
    """σ from (JᵀJ)⁻¹ must match the spread of estimates over noise draws (it is the CRB)."""
    k = 3000
    mel, hb = np.full(k, 0.04), np.full(k, 0.008)
    clean = pair_model.render(mel, hb, 0.9, 0.05)
    sigma = 0.001
    noisy = clean + RNG.normal(0, sigma, clean.shape)
    ref = invert(clean, pair_model, "six", noise=sigma)
    for mode, kwargs in (("six", {}), ("temporal", {"reference": ref})):
        maps = invert(noisy, pair_model, mode, noise=sigma, **kwargs)
        spread = np.std(maps.hemoglobin)
        reported = np.median(maps.uncertainty)
        print(f"\n{mode}: empirical σ(Ch) {spread:.2e}, reported {reported:.2e}")
        assert 0.7 < spread / reported < 1.4


def test_bad_texels_are_masked_and_counted_not_propagated(pair_model):
    px = pair_model.render(MEL[:6], HB[:6], 0.9, 0.05)
    px[0, 2] = np.nan
    px[1, 0] = -0.01
    px[2, 4] = 1.0
    px[3, :] = np.inf
    maps = invert(px, pair_model, "six", saturation=0.98, noise=1e-4)
    assert maps.counts() == {"ok": 2, "NaN/inf": 2, "zero/negative": 1, "saturated": 1}
    assert np.all(np.isnan(maps.hemoglobin[:4])) and np.all(np.isfinite(maps.hemoglobin[4:]))
    assert maps.summary()["solved"] == 2
    np.testing.assert_allclose(maps.hemoglobin[4:], HB[4:6], rtol=0.01)


def test_shapes_and_arguments_are_checked(pair_model):
    px = pair_model.render(MEL[:12], HB[:12]).reshape(3, 4, 6)
    maps = invert(px, pair_model)
    assert maps.hemoglobin.shape == (3, 4) and maps.hemoglobin.dtype == np.float32
    with pytest.raises(ValueError, match="6 channels"):
        invert(np.ones((4, 5)), pair_model)
    with pytest.raises(ValueError, match="needs six channels"):
        invert(np.ones((4, 3)), pair_model, "six")
    with pytest.raises(ValueError, match="mode"):
        invert(px, pair_model, "nine")
    with pytest.raises(ValueError, match="reference"):
        invert(px, pair_model, "temporal")
    with pytest.raises(ValueError, match="same texture layout"):
        invert(px, pair_model, "temporal", reference=np.ones((4, 3)))
    with pytest.raises(ValueError, match="floating"):
        invert(np.ones((2, 6), dtype=np.uint16), pair_model)


def test_progress_is_reported_and_can_cancel(pair_model):
    from studio.engine import Cancelled

    px = np.repeat(pair_model.render(MEL[:64], HB[:64]), 8192, axis=0)  # 524,288 texels = 2 blocks
    seen = []
    invert(px, pair_model, progress=lambda f, m: seen.append(f))
    assert seen == [0.5, 1.0]

    def cancel(f, m):
        raise Cancelled("stop")

    with pytest.raises(Cancelled):
        invert(px, pair_model, progress=cancel)


def test_stopping_rule_keeps_the_scatter_on_ill_conditioned_skin(pair_model):
    """Darker skin (melanin 0.15: σ(Ch)/Ch ≈ 35 %) is where Gauss-Newton stops on Δχ² < 0.01 or on a
    failed step below 0.1σ rather than at the iteration cap: the estimates must still scatter as
    the reported σ says, and their median stay within 0.2σ of the truth (it sits ≈ 0.1σ low, as it
    did with the old rule: the nonlinearity's per-texel bias, which the joint ROI estimate removes)."""
    k = 3000
    mel, hb = np.full(k, 0.15), np.full(k, 0.04)
    sigma = 0.0015
    noisy = pair_model.render(mel, hb, 0.9, 0.1) + RNG.normal(0, sigma, (k, 6))
    maps = invert(noisy, pair_model, "six", noise=sigma)
    ok = maps.valid
    spread = 1.4826 * np.median(np.abs(maps.hemoglobin[ok] - np.median(maps.hemoglobin[ok])))  # robust σ
    reported = np.median(maps.uncertainty[ok])
    print(f"\nσ(Ch): robust empirical {spread:.2e}, reported {reported:.2e}; "
          f"median {np.median(maps.hemoglobin[ok]):.4f} vs 0.04")
    assert 0.7 < spread / reported < 1.4
    assert abs(np.median(maps.hemoglobin[ok]) - 0.04) < 0.2 * spread
