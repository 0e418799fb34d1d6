"""The six-primary camera-pair model: pixel convention, lookup surfaces, persistence."""

import json

import numpy as np
import pytest

from studio.core import library
from studio.core.primaries import SixPrimaryModel


def test_white_diffuser_reads_one_and_specular_adds_to_every_channel(pair_model):
    white = pair_model.project(np.ones(33))
    np.testing.assert_allclose(white, 1.0, atol=1e-12)
    a = pair_model.render(0.04, 0.006, diffuse=0.8, specular=0.0)
    b = pair_model.render(0.04, 0.006, diffuse=0.8, specular=0.15)
    np.testing.assert_allclose(b - a, 0.15, atol=1e-12)
    np.testing.assert_allclose(pair_model.light_vector, 1.0)


def test_render_is_projection_of_the_skin_model(pair_model):
    r = pair_model.skin.reflectance(0.05, 0.01, **pair_model.skin_params)
    px = pair_model.render(0.05, 0.01, diffuse=0.7)
    resp = np.concatenate([pair_model.clear_response, pair_model.filtered_response], axis=1)
    expected = 0.7 * (r[:, None] * resp * pair_model.illuminant[:, None]).sum(0) / (resp * pair_model.illuminant[:, None]).sum(0)
    np.testing.assert_allclose(px, expected, rtol=1e-12)


def test_skin_is_red_and_the_filter_shifts_the_primaries(pair_model):
    px = pair_model.render(0.04, 0.006)
    r, g, b, rf, gf, bf = px
    assert r > g > b  # skin under white light
    # long-pass 475 nm removes the blue-end of the blue channel: filtered blue reads redder skin
    assert not np.allclose(px[:3], px[3:], atol=0.01)


def test_lookup_surfaces_match_the_model_at_their_nodes(pair_model):
    """At the nodes exactly; between them within 2e-4 median (96 hemoglobin nodes suffice)."""
    ax = pair_model.axes
    lut = pair_model.lut
    assert lut.shape == (192, 96, 6)   # melanin × hemoglobin nodes (science.md §3)
    np.testing.assert_allclose(ax.melanin, 0.5 * ax.u ** 3)
    for i, j in [(0, 0), (50, 70), (191, 95), (120, 30)]:
        np.testing.assert_allclose(lut[i, j], pair_model.render(ax.melanin[i], ax.hemoglobin[j]), rtol=1e-12)
    rng = np.random.default_rng(0)
    mel, hb = rng.uniform(0.005, 0.4, 2000), rng.uniform(0.001, 0.25, 2000)
    exact = pair_model.render(mel, hb)
    assert np.median(np.abs(pair_model.render_lut(mel, hb) - exact) / np.maximum(exact, 1e-3)) < 2e-4
    # monotone: more melanin and more blood darken every channel
    assert np.all(np.diff(lut[:, 60], axis=0) < 0)
    assert np.all(np.diff(lut[40, 5:], axis=0)[:, [0, 1, 3, 4]] < 0)


def test_save_and_load_round_trip_as_json_never_pickle(tmp_path, pair_model):
    path = tmp_path / "pair.json"
    pair_model.save(path)
    data = json.loads(path.read_text())
    assert data["format"] == "studio.camera-pair-model/1"
    again = SixPrimaryModel.load(path)
    np.testing.assert_allclose(again.render(0.03, 0.01, 0.9, 0.1), pair_model.render(0.03, 0.01, 0.9, 0.1))
    assert again.name == pair_model.name


@pytest.mark.parametrize("mutate, message", [
    (lambda d: d.update(format="something/1"), "not a camera-pair model"),
    (lambda d: d.update(wavelengths_nm=list(range(380, 711, 10))), "400-720"),
    (lambda d: d.pop("illuminant"), "missing field"),
    (lambda d: d.update(clear_response=[[1, 1, 1]] * 31), "33"),
])
def test_load_rejects_bad_model_files_clearly(tmp_path, pair_model, mutate, message):
    data = pair_model.to_dict()
    mutate(data)
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(data))
    with pytest.raises(ValueError, match=message):
        SixPrimaryModel.load(path)
    path.write_text("{not json")
    with pytest.raises(ValueError, match="not valid JSON"):
        SixPrimaryModel.load(path)


def test_model_checks_shapes_and_light():
    cam = library.camera_response()
    with pytest.raises(ValueError, match="33"):
        SixPrimaryModel(cam[:30], cam, np.ones(33))
    with pytest.raises(ValueError, match="non-negative"):
        SixPrimaryModel(cam, -cam, np.ones(33))
    with pytest.raises(ValueError, match="no light"):
        SixPrimaryModel(cam, cam * 0, np.ones(33))


def test_round_off_below_zero_is_clipped_with_a_warning_real_negatives_and_nan_are_refused():
    """colour-science's spectral alignment leaves −2e-19 where a measured curve is 0 (issue 12)."""
    cam = library.camera_response()
    rounded = cam.copy()
    rounded[-1, 2] = -2e-19
    light = np.ones(33)
    light[0] = -1e-18
    with pytest.warns(RuntimeWarning, match=r"clear_response: 1 value\(s\) below zero"):
        with pytest.warns(RuntimeWarning, match="illuminant"):
            model = SixPrimaryModel(rounded, cam, light)
    assert model.clear_response.min() == 0.0 and model.illuminant.min() == 0.0
    np.testing.assert_array_equal(model.clear_response[:-1], cam[:-1])
    bad = cam.copy()
    bad[5, 1] = -1e-3 * cam.max()
    with pytest.raises(ValueError, match="filtered_response must be non-negative: its minimum"):
        SixPrimaryModel(cam, bad, np.ones(33))
    bad[5, 1] = np.nan
    with pytest.raises(ValueError, match="filtered_response must be finite"):
        SixPrimaryModel(cam, bad, np.ones(33))
