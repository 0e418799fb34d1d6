"""The two-layer skin model: physical sanity, analytic derivatives, vectorisation, bad input."""

import numpy as np
import pytest

from studio.core.skin import PARAM_NAMES, SkinModel, default_model
from studio.core.spectra import WAVELENGTHS

BAND = {int(w): i for i, w in enumerate(WAVELENGTHS)}


@pytest.fixture(scope="module")
def skin():
    return default_model()


def _random_params(skin, n, rng):
    out = {}
    for name in PARAM_NAMES:
        lo, hi = skin.parameters[name].bounds
        out[name] = rng.uniform(lo, hi, n) if not skin.parameters[name].log else np.exp(rng.uniform(np.log(lo), np.log(hi), n))
    return out


def test_reflectance_is_in_0_1_over_the_whole_parameter_space(skin):
    rng = np.random.default_rng(3)
    params = _random_params(skin, 5000, rng)
    params["surface"] = np.zeros(5000)
    r = skin.reflectance(**params)
    assert r.shape == (5000, 33)
    assert np.all(np.isfinite(r)) and r.min() >= 0.0 and r.max() <= 1.0


def test_more_melanin_is_darker_in_every_band(skin):
    cm = np.array([0.01, 0.03, 0.08, 0.2, 0.45])
    r = skin.reflectance(cm, 0.006)
    assert np.all(np.diff(r, axis=0) < 0)
    # melanin absorbs most in the blue: the blue/red ratio falls with melanin
    assert np.all(np.diff(r[:, BAND[450]] / r[:, BAND[650]]) < 0)


def _dip_depth(r, at, left, right):
    """Relative depth of a dip: 1 − R(at) / (the chord between R(left) and R(right))."""
    t = (at - left) / (right - left)
    chord = r[..., BAND[left]] * (1 - t) + r[..., BAND[right]] * t
    return 1.0 - r[..., BAND[at]] / chord


def test_hemoglobin_dips_at_soret_and_q_bands_deepen_with_blood(skin):
    ch = np.array([0.001, 0.002, 0.004, 0.008, 0.015, 0.03])
    r = skin.reflectance(0.03, ch)
    q540 = _dip_depth(r, 540, 520, 560)
    q575 = _dip_depth(r, 580, 560, 600)
    soret = _dip_depth(r, 420, 400, 460)
    assert np.all(q540 > 0) and np.all(q575 > 0) and np.all(soret > 0)
    assert np.all(np.diff(q540) > 0) and np.all(np.diff(q575) > 0)
    # the Soret band absorbs ~20x more than the Q bands: it deepens up to typical blood (0.8 %)
    # and then saturates as the whole blue is absorbed
    assert np.all(np.diff(soret[:4]) > 0)
    # the local minima themselves, at typical blood
    mid = r[3]
    assert mid[BAND[540]] < mid[BAND[530]] and mid[BAND[540]] < mid[BAND[550]]
    assert min(mid[BAND[570]], mid[BAND[580]]) < mid[BAND[560]]


def test_red_reflectance_is_that_of_real_light_skin(skin):
    # light skin reflects ~0.4-0.6 at 650 nm (Xiao 2016 medians ~0.45); the defaults are such skin
    r = skin.reflectance()
    assert 0.35 < r[BAND[650]] < 0.65
    assert 0.08 < r[BAND[420]] < 0.25


def test_analytic_jacobian_matches_finite_differences(skin):
    p = dict(melanin=0.05, hemoglobin=0.02, melanin_blend=0.6, oxygenation=0.7, epidermis_thickness=0.1,
             scattering=0.7, mie_power=1.2, dermis_scattering=0.4, surface=0.02)
    _, jac = skin.reflectance_and_jacobian(**p)
    for k, name in enumerate(PARAM_NAMES):
        h = 1e-6 * max(abs(p[name]), 1e-3)
        fd = (skin.reflectance(**{**p, name: p[name] + h}) - skin.reflectance(**{**p, name: p[name] - h})) / (2 * h)
        np.testing.assert_allclose(jac[:, k], fd, rtol=1e-5, atol=1e-8, err_msg=name)


def test_parameters_broadcast_and_defaults_can_be_overridden():
    skin = SkinModel(oxygenation=0.9)
    r = skin.reflectance(np.array([0.02, 0.05])[:, None], np.array([0.004, 0.008, 0.016])[None, :])
    assert r.shape == (2, 3, 33)
    np.testing.assert_allclose(r[1, 2], skin.reflectance(0.05, 0.016))
    assert not np.allclose(skin.reflectance(), default_model().reflectance())


def test_bad_parameters_are_named(skin):
    with pytest.raises(TypeError, match="blood"):
        skin.reflectance(0.02, 0.01, blood=0.3)
    with pytest.raises(ValueError, match="hemoglobin"):
        skin.reflectance(0.02, np.array([0.01, np.nan]))
    with pytest.raises(TypeError):
        SkinModel(blood=0.1)


def test_every_parameter_documents_its_unit_and_prior(skin):
    for name, spec in skin.parameters.items():
        assert spec.unit and spec.bounds[0] < spec.default <= spec.bounds[1] or name == "surface"
        assert spec.bounds[0] <= spec.prior_mean <= spec.bounds[1]
