"""Spectral response estimation on real measured cameras and real chart spectra.

Charts: the ColorChecker 24 (Ohta's spectra) and the 140-patch SG-like set of
:mod:`studio.core.charts`, under the studio's LED illuminant, 1 % multiplicative patch noise.
The camera under test is always left out of the prior's basis.
"""

from __future__ import annotations

import numpy as np
import pytest

from studio.core import library
from studio.core.radiometric import (estimate_response, relative_full_scale_rmse, reprojection_delta_e,
                                     chart_xyz)
from studio.core.response_prior import PRIOR_CAMERAS, known_camera_responses, response_basis
from studio.core.charts import chart

LIGHT = library.illuminant(library.DEFAULT_ILLUMINANT)


@pytest.fixture(scope="module")
def radiance() -> np.ndarray:
    refl = np.vstack([chart("colorchecker24").spectra, chart("sg140").spectra])
    return refl * LIGHT[None, :]


def _observe(radiance, response, seed, noise=0.01):
    rng = np.random.default_rng(seed)
    y = radiance @ response
    return y * (1.0 + noise * rng.standard_normal(y.shape))


@pytest.mark.parametrize("camera, limit", [("Nikon 5100 (NPL)", 0.06), ("Canon EOS 5DMark II", 0.04),
                                           ("Sigma SDMerill (NPL)", 0.09)])
def test_prior_recovers_a_camera_left_out_of_it_better_than_the_baselines(radiance, camera, limit):
    truth = known_camera_responses()[camera]
    y = _observe(radiance, truth, seed=1)
    err = {m: relative_full_scale_rmse(estimate_response(radiance, y, method=m, prior_exclude=(camera,),
                                                         heldout=False).curves, truth, LIGHT).mean()
           for m in ("pinv", "tikhonov", "smooth", "prior")}
    assert err["prior"] < limit
    assert err["prior"] <= err["smooth"] + 1e-3 < err["tikhonov"] + 1e-3
    assert err["pinv"] > 1.0          # the unregularised pseudo-inverse is noise (science notes §4)
    assert err["tikhonov"] > 1.5 * err["prior"]


def test_left_out_camera_is_not_in_the_basis():
    basis = response_basis(("Canon EOS 5DMark II",))
    assert basis.cameras == ("Nikon 5100 (NPL)", "Sigma SDMerill (NPL)")
    canon = known_camera_responses()["Canon EOS 5DMark II"]
    for c in range(3):
        v = basis.vectors[c]
        np.testing.assert_allclose(v.T @ v, np.eye(v.shape[1]), atol=1e-10)
        unit = canon[:, c] / np.linalg.norm(canon[:, c])
        assert np.linalg.norm(unit - v @ (v.T @ unit)) > 0.02  # not reproduced exactly by the others
    full = response_basis()
    assert set(full.cameras) == set(PRIOR_CAMERAS)
    with pytest.raises(KeyError, match="not a prior camera"):
        response_basis(("Nikon D1",))


def test_result_fields_shapes_and_held_out_predictions(radiance):
    truth = known_camera_responses()["Canon EOS 5DMark II"]
    y = _observe(radiance, truth, seed=2)
    est = estimate_response(radiance, y, prior_exclude=("Canon EOS 5DMark II",))
    j = radiance.shape[0]
    assert est.method == "prior" and est.curves.shape == est.uncertainty.shape == (33, 3)
    assert est.residuals.shape == est.predicted.shape == est.heldout.shape == (j, 3)
    np.testing.assert_allclose(est.predicted, radiance @ est.curves)
    np.testing.assert_allclose(est.residuals, y - est.predicted)
    assert np.all(est.curves >= 0) and np.all(est.uncertainty >= 0)
    assert 0 < est.alpha and 0 < est.beta
    # held-out predictions are worse than the fit, but not by much (the model is right)
    assert np.all(est.heldout_rms > est.rms)
    assert np.all(est.heldout_rms < 1.3 * est.rms)
    # residuals ≈ the 1 % noise that was added
    rel = est.residuals / y
    assert 0.007 < np.std(rel) < 0.013
    assert set(est.summary()) >= {"method", "alpha", "beta", "rms", "heldout_rms"}


def test_uncertainty_covers_the_truth(radiance):
    """The posterior 1σ is a calibrated error bar: ≈ 95 % of bands within 2σ (≥ 85 % asserted)."""
    cover = []
    for k, (name, truth) in enumerate(known_camera_responses().items()):
        y = _observe(radiance, truth, seed=10 + k)
        est = estimate_response(radiance, y, prior_exclude=(name,), heldout=False)
        scale = LIGHT @ est.curves / (LIGHT @ truth)          # compare on the estimate's scale
        cover.append(np.abs(est.curves - truth * scale) < 2 * est.uncertainty)
    assert np.mean(cover) > 0.85
    # … and it is not vacuous: a few % of the curve's peak, not its whole range
    assert np.median(est.uncertainty / est.curves.max(axis=0)) < 0.08


def test_noise_free_recovery_is_tight(radiance):
    truth = known_camera_responses()["Canon EOS 5DMark II"]
    est = estimate_response(radiance, radiance @ truth, prior_exclude=("Canon EOS 5DMark II",), heldout=False)
    assert relative_full_scale_rmse(est.curves, truth, LIGHT).max() < 0.03
    np.testing.assert_allclose(est.predicted, radiance @ truth, rtol=0.01, atol=1e-3 * (radiance @ truth).max())


def test_filtered_camera_with_its_transmittance(radiance):
    _, trans = library.load_filter("bandpass-500-600")
    truth = known_camera_responses()["Canon EOS 5DMark II"] * trans[:, None]
    y = _observe(radiance, truth, seed=4)
    est = estimate_response(radiance, y, transmittance=trans, prior_exclude=("Canon EOS 5DMark II",))
    assert relative_full_scale_rmse(est.curves, truth, LIGHT).mean() < 0.04
    blocked = trans < 0.01
    assert est.curves[blocked].max() < 0.02 * est.curves.max()
    # without telling it the filter, smoothness rounds the filter's edges off and does worse
    plain = estimate_response(radiance, y, prior_exclude=("Canon EOS 5DMark II",), heldout=False)
    assert relative_full_scale_rmse(plain.curves, truth, LIGHT).mean() > relative_full_scale_rmse(
        est.curves, truth, LIGHT).mean()


def test_reprojection_delta_e(radiance):
    truth = known_camera_responses()["Nikon 5100 (NPL)"]
    y = radiance @ truth
    np.testing.assert_allclose(reprojection_delta_e(y, y, radiance, LIGHT), 0.0, atol=1e-9)
    de = reprojection_delta_e(y, y * 1.01, radiance, LIGHT)
    assert np.all(de > 0) and np.median(de) < 1.0      # 1 % brighter: a fraction of a ΔE
    xyz, white = chart_xyz(radiance, LIGHT)
    assert white[1] == pytest.approx(1.0) and np.all(xyz[:, 1] < 1.0)


def test_bad_input_is_refused_clearly(radiance):
    y = radiance @ known_camera_responses()["Nikon 5100 (NPL)"]
    with pytest.raises(ValueError, match="33 bands"):
        estimate_response(radiance[:, :30], y)
    with pytest.raises(ValueError, match=r"\(J, 3\)"):
        estimate_response(radiance, y[:-1])
    with pytest.raises(ValueError, match="finite"):
        bad = y.copy()
        bad[3, 1] = np.nan
        estimate_response(radiance, bad)
    with pytest.raises(ValueError, match="unknown method"):
        estimate_response(radiance, y, method="magic")
    with pytest.raises(ValueError, match="at least 4"):
        estimate_response(radiance[:3], y[:3])
