"""The filter advisor ranks filters by the hemoglobin Cramér-Rao bound and their transmittance."""

import numpy as np
import pytest

from studio.core import library
from studio.core.chromophores import invert
from studio.core.filter_advisor import hemoglobin_crb, rank_filters
from studio.core.primaries import SixPrimaryModel


@pytest.fixture(scope="module")
def ranking():
    filters = {n: library.load_filter(n)[1] for n in library.filter_names()}
    return rank_filters(library.camera_response(), library.illuminant(), filters)


def test_ranking_is_sorted_and_flags_dark_filters(ranking):
    scores, reference = ranking
    usable = [s for s in scores if not s.too_dark]
    assert [s.rank for s in scores] == list(range(1, len(scores) + 1))
    assert all(a.hb_error_six <= b.hb_error_six for a, b in zip(usable, usable[1:]))
    assert all(s.transmittance < 0.25 for s in scores if s.too_dark)
    assert any(s.too_dark for s in scores)  # long-pass 600 nm leaves too little light
    # temporal mode (melanin known) is always better conditioned than six free unknowns
    assert all(s.hb_error_temporal < s.hb_error_six for s in scores)
    # duplicating the clear camera gives no information on the specular term
    assert reference["six_without_filter"] == np.inf
    # the predicted 25-texel ROI error sits above the mismatch floor's median, finite for usable filters
    assert all(0.1 < s.roi_error_25 < 1.0 for s in usable)
    print("\n" + "\n".join(f"{s.rank:2d} {s.name:18s} six {s.hb_error_six:.3f} temporal {s.hb_error_temporal:.3f} "
                           f"T {s.transmittance:.2f}" for s in scores))


@pytest.mark.realdata
def test_on_real_skin_the_default_filter_is_among_the_advisors_first(xiao_spectra):
    """Ranked by the blood-change error measured on real spectra (not only the bound)."""
    filters = {n: library.load_filter(n)[1] for n in library.filter_names()}
    scores, _ = rank_filters(library.camera_response(), library.illuminant(), filters,
                             spectra=xiao_spectra[::32])
    print("\n" + "\n".join(f"{s.rank:2d} {s.name:18s} change error {s.change_error:.3f} "
                            f"six bound {s.hb_error_six:.3f} T {s.transmittance:.2f}" for s in scores))
    assert library.DEFAULT_FILTER in [s.name for s in scores[:3]]
    assert all(a.change_error <= b.change_error for a, b in zip(scores, scores[1:]) if not b.too_dark)


def test_bound_predicts_the_inversion_error_under_noise():
    """The CRB is a lower bound the actual six-mode inversion approaches at moderate noise."""
    model = SixPrimaryModel.from_library()
    rng = np.random.default_rng(5)
    k = 4000
    clean = model.render(np.full(k, 0.04), np.full(k, 0.008), 1.0, 0.05)
    rel_noise = 0.002
    noisy = clean * (1 + rel_noise * rng.standard_normal(clean.shape))
    maps = invert(noisy, model, "six", noise=rel_noise * clean.mean())
    empirical = np.std(maps.hemoglobin) / 0.008
    bound = hemoglobin_crb(model, {"melanin": np.array([0.04]), "hemoglobin": np.array([0.008])},
                           noise=rel_noise, specular=0.05)[0]
    print(f"\nσ(Ch)/Ch: empirical {empirical:.3f}, Cramér-Rao bound {bound:.3f}")
    assert 0.8 * bound < empirical < 1.5 * bound


def test_predicted_roi_error_falls_with_texels_to_the_mismatch_floor(pair_model):
    from studio.core.filter_advisor import predicted_roi_error
    from studio.core.roi_estimate import MISMATCH_FLOOR

    e = [predicted_roi_error(pair_model, texels=n) for n in (1, 25, 400, 10 ** 6)]
    assert e[0] > e[1] > e[2] > e[3]
    assert e[3] == pytest.approx(0.6745 * MISMATCH_FLOOR, rel=1e-3)  # median |N(0, floor·k)| / k
    stat = [predicted_roi_error(pair_model, texels=n, mismatch_floor=0.0) for n in (25, 100)]
    assert stat[0] == pytest.approx(2 * stat[1], rel=1e-6)  # the bound averages down as 1/√N
    assert predicted_roi_error(pair_model, texels=25, noise=0.01) > e[1]
