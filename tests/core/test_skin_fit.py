"""Fitting the skin model to spectra: recovery on model spectra, and the targets on real skin."""

import numpy as np
import pytest

from studio.core.skin import default_model, fit_reflectance


def test_fit_recovers_melanin_and_hemoglobin_of_model_spectra():
    skin = default_model()
    rng = np.random.default_rng(7)
    n = 300
    truth = dict(melanin=np.exp(rng.uniform(np.log(0.015), np.log(0.15), n)),
                 hemoglobin=np.exp(rng.uniform(np.log(0.002), np.log(0.03), n)),
                 oxygenation=rng.uniform(0.5, 0.9, n), surface=rng.uniform(0.01, 0.04, n))
    spectra = skin.reflectance(**truth)
    fit = fit_reflectance(spectra)
    assert fit.valid.all()
    assert np.median(fit.rmse) < 1e-3
    # melanin trades off against the eu/pheomelanin blend, which only its prior pins (its prior
    # mean 0.7 differs from the truth 0.5 here), so melanin is recovered less tightly (7 % vs 3.5 %)
    for name, tol in (("melanin", 0.10), ("hemoglobin", 0.05)):
        rel = np.abs(fit.params[name] - truth[name]) / truth[name]
        assert np.median(rel) < tol, (name, np.median(rel))


def test_invalid_spectra_are_rejected_and_reported_not_propagated():
    skin = default_model()
    spectra = np.repeat(skin.reflectance()[None], 4, axis=0)
    spectra[1, 5] = np.nan
    spectra[2] *= 4.0  # reflectance above 1.5: not a reflectance
    fit = fit_reflectance(spectra)
    assert fit.valid.tolist() == [True, False, False, True]
    assert np.isnan(fit.rmse[1]) and np.isnan(fit.melanin[2])
    assert "2 spectra rejected" in fit.notes[0]


def test_weights_ignore_bands_and_shapes_are_checked():
    skin = default_model()
    r = skin.reflectance(0.04, 0.008)
    spoiled = r.copy()
    spoiled[:3] = 0.9  # a broken blue end
    w = np.ones(33)
    w[:3] = 0
    fit = fit_reflectance(spoiled[None], weights=w)
    assert fit.rmse[0] < 1e-3
    with pytest.raises(ValueError, match="33"):
        fit_reflectance(np.ones((3, 31)))


@pytest.mark.realdata
def test_targets_on_the_xiao_2016_real_skin_spectra(xiao_spectra):
    """Issue targets: median RMSE <= 0.006, p90 <= 0.015, < 5 % of fits at a bound."""
    fit = fit_reflectance(xiao_spectra)
    s = fit.summary()
    print(f"\nXiao 2016 fit: {s}")
    assert s["n"] >= 4380
    assert s["median_rmse"] <= 0.006
    assert s["p90_rmse"] <= 0.015
    assert s["fraction_at_bound"] < 0.05
    # physically plausible: inside the literature ranges the bounds encode, not piled at them
    assert 0.01 < np.median(fit.melanin) < 0.2 and 0.001 < np.median(fit.hemoglobin) < 0.05
    assert 0.4 < np.median(fit.oxygenation) < 0.95
    assert 0.0 < np.median(fit.surface) < 0.06  # "specular included" of a contact instrument
