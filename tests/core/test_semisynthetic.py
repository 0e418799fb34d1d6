"""The thesis's core claim on real skin: a blood change is tracked under changing specular
reflection by six primaries in temporal mode, and not by RGB alone (science notes §2)."""

import numpy as np
import pytest

from studio.core.semisynthetic import impose_blood_change, track_blood_change

pytestmark = pytest.mark.realdata


def test_imposed_change_darkens_the_hemoglobin_bands_of_real_spectra(xiao_spectra):
    r0, r1, fit = impose_blood_change(xiao_spectra[::20], 0.5)
    ratio = np.median(r1 / r0, axis=0)
    assert np.all(ratio <= 1.0 + 1e-9)
    assert ratio[14] < ratio[26] and ratio[17] < ratio[26]  # 540/570 nm absorb more than 660 nm
    assert ratio[30] > 0.97  # the red end barely changes


def test_temporal_mode_recovers_a_blood_change_on_real_spectra_under_specular(xiao_spectra, pair_model):
    """+50 % blood, specular 0-0.2 per frame, 0.5 % noise: temporal within 15 % on 5×5 ROIs."""
    spectra = xiao_spectra[::4]
    roi = track_blood_change(spectra, pair_model, 0.5, roi=25, noise=0.005, specular_max=0.2)
    texel = track_blood_change(spectra, pair_model, 0.5, roi=1, noise=0.005, specular_max=0.2)
    print(f"\n+50 % blood, {len(spectra)} Xiao spectra, median |k̂ − k|/k:"
          f"\n  5×5 ROI: {roi.median_error}\n  texel:   {texel.median_error}")
    assert roi.median_error["temporal"] <= 0.15
    # the RGB-only baseline cannot separate the specular change from the blood change
    assert roi.median_error["three"] > 3 * roi.median_error["temporal"]
    assert texel.median_error["temporal"] < texel.median_error["three"]
