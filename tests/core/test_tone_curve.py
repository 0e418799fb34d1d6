"""Tone curves without RAW, and the joint tone/response solve on the virtual rig's cameras.

Ground truth: the cameras of :func:`studio.synth.cameras.make_rig_layout` (perturbed measured
responses, the filter on the right camera of each pair, BT.709-like tone curves with pedestal and
knee, per-channel gains). Chart codes are the true linear values (white-balanced convention × the
camera's gains) with 1 % patch noise, encoded by the true tone curve, plus 0.3/255 code noise.
"""

from __future__ import annotations

import numpy as np
import pytest

from studio.core import library
from studio.core.radiometric import relative_full_scale_rmse
from studio.core.tone_curve import (ChannelTone, ToneFit, calibrate_camera_response, fit_tone_channel,
                                    gamma_encode, neutral_mask)
from studio.core.transfer import tone_curve
from studio.synth.cameras import make_rig_layout
from studio.core.charts import chart


@pytest.fixture(scope="module")
def rig_setup():
    rig = make_rig_layout(320, 240, seed=11)
    light = library.illuminant(rig.illuminant)
    _, trans = library.load_filter(rig.filter_name)
    refl = np.vstack([chart("colorchecker24").spectra, chart("sg140").spectra])
    neutral = neutral_mask(refl)
    return rig, light, trans, refl * light[None, :], neutral


def _codes(camera, radiance, light, seed):
    rng = np.random.default_rng(seed)
    rho = radiance @ camera.response / (light @ camera.response)        # pixel convention
    x = camera.gains * rho * (1.0 + 0.01 * rng.standard_normal(rho.shape))
    return np.clip(camera.tone.encode(x) + 0.3 / 255 * rng.standard_normal(rho.shape), 0, 1)


@pytest.fixture(scope="module")
def calibrated(rig_setup):
    rig, light, trans, radiance, neutral = rig_setup
    out = {}
    for k, cam in enumerate(rig.cameras):
        codes = _codes(cam, radiance, light, seed=100 + k)
        out[cam.id] = (codes, calibrate_camera_response(radiance, codes, neutral, light,
                                                        transmittance=trans if cam.filter_name else None))
    return out


def test_rig_responses_recovered_within_3_percent(rig_setup, calibrated):
    rig, light, *_ = rig_setup
    errs = {c.id: relative_full_scale_rmse(calibrated[c.id][1].response.curves, c.response, light)
            for c in rig.cameras}
    assert np.mean([e.mean() for e in errs.values()]) < 0.03
    assert max(e.max() for e in errs.values()) < 0.06
    for cam in rig.cameras:
        res = calibrated[cam.id][1]
        np.testing.assert_allclose(light @ res.response.curves, 1.0, rtol=1e-9)   # white reads 1


def test_rig_tone_curves_recovered_within_1_percent(rig_setup, calibrated):
    rig, *_ = rig_setup
    for cam in rig.cameras:
        codes, res = calibrated[cam.id]
        for c, ch in enumerate(res.tone.channels):
            v = np.linspace(codes[:, c].min(), codes[:, c].max(), 300)    # the range the chart covers
            truth = cam.tone.decode(v) / cam.gains[c]
            assert np.max(np.abs(ch.decode(v) - truth)) < 0.01, (cam.id, c, ch.model)
        # the decoded patches are the pixel-convention values, close to what the camera saw
        assert res.linear.shape == codes.shape
        np.testing.assert_allclose(res.tone.encode(res.linear), codes, atol=2e-3)


def test_joint_solve_improves_on_the_neutral_only_curve(rig_setup, calibrated):
    """Coloured patches constrain the tone curve too: the alternation converged and moved."""
    rig, *_ = rig_setup
    for cam in rig.cameras:
        res = calibrated[cam.id][1]
        assert res.history and res.history[-1]["change"] < res.history[0]["change"]
        assert 1 <= res.iterations <= 8


def test_gamma_model_recovers_an_offset_gamma_curve():
    rng = np.random.default_rng(0)
    truth = {"pedestal": 0.02, "gain": 0.55, "gamma": 0.47, "offset": 0.099}
    rho = rng.uniform(0.03, 0.9, 60)
    code = gamma_encode(rho, truth) + 0.2 / 255 * rng.standard_normal(60)
    ch = fit_tone_channel(code, rho)
    assert ch.model == "gamma"
    grid = np.linspace(0.03, 0.9, 100)
    assert np.max(np.abs(ch.decode(gamma_encode(grid, truth)) - grid)) < 0.004
    assert ch.params["gamma"]["gamma"] == pytest.approx(0.47, abs=0.03)
    assert set(ch.heldout_rms) == {"gamma", "monotone"}


def test_monotone_model_wins_on_a_curve_outside_the_gamma_family():
    # a log-like camcorder curve (a "cine" gamma): code = log(1 + 40x)/log(41) at x = 0.6 ρ
    rng = np.random.default_rng(1)
    rho = np.sort(rng.uniform(0.02, 0.95, 150))
    encode = lambda r: np.log1p(40 * 0.6 * r) / np.log(41)
    code = encode(rho) + 0.3 / 255 * rng.standard_normal(rho.size)
    ch = fit_tone_channel(code, rho)
    assert ch.model == "monotone"
    assert ch.heldout_rms["monotone"] < ch.heldout_rms["gamma"]
    grid = np.linspace(0.03, 0.9, 100)
    assert np.max(np.abs(ch.decode(encode(grid)) - grid)) < 0.005       # of the white diffuser
    # strictly monotone, and the inverse is the inverse
    v = np.linspace(0, 1, 500)
    assert np.all(np.diff(ch.curve.encode(v)) > 0)
    np.testing.assert_allclose(ch.encode(ch.decode(encode(grid))), encode(grid), atol=1e-4)


def test_nominal_bt709_through_the_tone_curve_class():
    bt = tone_curve("bt709")
    rho = np.linspace(0.02, 0.95, 40)
    ch = fit_tone_channel(bt.encode(rho), rho, model="gamma")
    np.testing.assert_allclose(ch.decode(bt.encode(rho)), rho, atol=3e-3)


def test_tone_fit_round_trips_through_json_dicts(calibrated):
    import json

    res = next(iter(calibrated.values()))[1]
    back = ToneFit.from_dict(json.loads(json.dumps(res.tone.to_dict())))
    v = np.linspace(0.05, 0.95, 50)[:, None].repeat(3, axis=1)
    np.testing.assert_allclose(back.decode(v), res.tone.decode(v))
    assert isinstance(back.channels[0], ChannelTone)


def test_clear_errors(rig_setup):
    _, light, _, radiance, neutral = rig_setup
    codes = np.full((radiance.shape[0], 3), 0.5)
    few = np.zeros_like(neutral)
    few[:3] = True
    with pytest.raises(ValueError, match="at least 4 neutral"):
        calibrate_camera_response(radiance, codes, few, light)
    with pytest.raises(ValueError, match=r"codes must be \(J, 3\)"):
        calibrate_camera_response(radiance, codes[:-1], neutral, light)
    with pytest.raises(ValueError, match="unknown tone model"):
        fit_tone_channel(np.linspace(0, 1, 20), np.linspace(0, 1, 20), model="spline")
    with pytest.raises(ValueError, match="at least 12"):
        fit_tone_channel(np.linspace(0.1, 0.9, 8), np.linspace(0.1, 0.9, 8), model="monotone")


def test_neutral_mask_and_code_checks(rig_setup):
    refl = chart("colorchecker24").spectra
    mask = neutral_mask(refl)
    assert mask.sum() == 4 and np.all(mask[20:24])        # neutral 6.5 … black; white falls toward blue
    _, light, _, radiance, neutral = rig_setup
    codes = np.full((radiance.shape[0], 3), 0.5)
    codes[0, 0] = 1.0
    with pytest.raises(ValueError, match="saturated"):
        calibrate_camera_response(radiance, codes, neutral, light)
    codes[0, 0] = np.nan
    with pytest.raises(ValueError, match="finite"):
        calibrate_camera_response(radiance, codes, neutral, light)


def test_knee_is_fitted_when_the_codes_reach_the_highlights(rig_setup):
    """Over the full range (an exposure series, or a brighter chart) the virtual camcorder's curve —
    pedestal, perturbed exponent, highlight knee — and its gain come back."""
    rig, *_ = rig_setup
    rng = np.random.default_rng(5)
    cam = rig.cameras[0]
    gain = cam.gains[1]
    x = rng.uniform(0.01, 0.97, 120)                     # camera-linear, up to near clipping
    code = cam.tone.encode(x) + 0.3 / 255 * rng.standard_normal(x.size)
    ch = fit_tone_channel(code, x / gain)
    assert ch.model == "gamma" and "knee" in ch.params["gamma"]
    v = np.linspace(code.min(), code.max(), 300)
    truth = cam.tone.decode(v) / gain                     # up to ≈ 2 × white
    assert np.max(np.abs(ch.decode(v) - truth)) < 0.01
    assert np.max(np.abs(ch.decode(v) - truth)[truth > 0.1] / truth[truth > 0.1]) < 0.005
    assert ch.gain == pytest.approx(gain, rel=0.01)
    no_knee = fit_tone_channel(code, x / gain, knee=False, model="gamma")
    assert np.max(np.abs(no_knee.decode(v) - cam.tone.decode(v) / gain)) > 0.02


def test_rig_uncertainty_is_an_error_bar(rig_setup, calibrated):
    """The posterior 1σ of the joint solve (tone-curve error not included) still covers most of
    the truth: measured ≈ 85 % of bands within 2σ over 16 cameras (95 % would be exact)."""
    rig, light, *_ = rig_setup
    cover = []
    for cam in rig.cameras:
        res = calibrated[cam.id][1].response
        truth = cam.response / (light @ cam.response)[None, :]
        cover.append(np.mean(np.abs(res.curves - truth) < 2 * res.uncertainty))
        assert np.all(res.uncertainty >= 0) and np.all(np.isfinite(res.uncertainty))
    assert np.mean(cover) > 0.75
