"""The inspector's ROI figures and time curves (studio.app.inspector, Qt-free): the joint
estimator on a texture, with its 1σ — what the GUI and the CLI show."""

import numpy as np
import pytest

from studio.app.inspector import roi_estimate, roi_time_curve


def _patch(model, rng, hemoglobin, size=20, melanin=0.06, noise=0.0015):
    wd = rng.uniform(0.7, 1.0, (size, size))
    ws = rng.uniform(0.0, 0.15, (size, size))
    px = model.render_lut(melanin, hemoglobin, wd, ws).astype(float)
    return px + noise * rng.standard_normal(px.shape)


def test_roi_estimate_of_the_sample_face_per_mode(pair_model):
    from studio.synth.sample_texture import make_sample

    sample = make_sample(128)
    rows, cols = slice(60, 75), slice(30, 45)  # on a cheek
    truth = {k: sample.truth[k]["hemoglobin"][rows, cols] for k in ("neutral", "flushed")}
    now, ref = sample.frames["flushed"], sample.frames["neutral"]
    six = roi_estimate(now, sample.model, "six", rows, cols)
    assert six["texels"] == 225 and six["hemoglobin"][1] > 0
    assert six["hemoglobin"][0] == pytest.approx(truth["flushed"].mean(), rel=0.1)
    delta = roi_estimate(now, sample.model, "delta", rows, cols, reference=ref)
    k_true = truth["flushed"].mean() / truth["neutral"].mean() - 1.0
    k, sigma = delta["relative_change"]
    assert abs(k - k_true) < max(2 * sigma, 0.05)
    assert delta["reference_hemoglobin"][0] == pytest.approx(truth["neutral"].mean(), rel=0.1)
    assert delta["delta_hemoglobin"][0] == pytest.approx(delta["hemoglobin"][0] - delta["reference_hemoglobin"][0])
    with pytest.raises(ValueError, match="needs a reference"):
        roi_estimate(now, sample.model, "temporal", rows, cols)
    masked = now.copy()
    masked[rows, cols] = np.nan
    with pytest.raises(ValueError, match="no usable texels"):
        roi_estimate(masked, sample.model, "six", rows, cols)


def test_time_curve_takes_melanin_from_all_neutral_frames_and_tracks_the_change(pair_model):
    rng = np.random.default_rng(11)
    truth = [0.008, 0.008, 0.010, 0.012, 0.008]
    frames = [_patch(pair_model, rng, h) for h in truth]
    curve = roi_time_curve(frames, pair_model, slice(None), slice(None), neutral=(0, 1))
    assert curve["melanin"] == pytest.approx(0.06, rel=0.05)
    k_true = np.array(truth) / 0.008 - 1.0
    err = np.abs(curve["relative_change"] - k_true)
    assert np.all(err <= 3 * curve["relative_change_sigma"] + 1e-3)
    np.testing.assert_allclose(curve["hemoglobin"], truth, rtol=0.08)
    assert curve["texels"].tolist() == [400] * 5
    with pytest.raises(ValueError, match="neutral frames"):
        roi_time_curve(frames, pair_model, slice(None), slice(None), neutral=(7,))
