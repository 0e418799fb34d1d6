"""Assembled global-shutter frames against the truth's reference image of the same flash."""

from __future__ import annotations

import numpy as np
import pytest
from sync_truth import reference_error, truth_tones

from studio.sync import FlashReader, SyncError
from studio.sync.reader import flash_weights

TAKE = "neutral"


def test_flashes_are_numbered_as_the_truth(synced, truth):
    session, _ = synced
    with FlashReader(session, tones=truth_tones(truth)) as r:
        assert r.flashes(TAKE) == list(range(len(truth.flash_times(TAKE))))
        f = truth.reference_flash(TAKE)
        assert r.time_s(TAKE, f) == pytest.approx(truth.flash_times(TAKE)[f], abs=1e-6)


def test_assembled_frames_equal_the_reference_within_noise(synced, truth):
    session, _ = synced
    f = truth.reference_flash(TAKE)
    split_seen = 0
    with FlashReader(session, tones=truth_tones(truth)) as r:
        for cam in r.cameras(TAKE):
            frame = r.image(TAKE, f, cam)
            assert frame.linear.shape == (240, 320, 3) and frame.linear.dtype == np.float32
            np.testing.assert_allclose(frame.weight, 1.0, atol=1e-6)   # the whole flash, every row
            e = reference_error(frame, truth, TAKE, cam, fit_scale=False)
            # no systematic error beyond 1 % of the linear value, and per pixel no more than a
            # single unsplit frame's noise
            assert abs(e.median_bias) <= 0.01
            assert e.median_rel <= e.noise_rel * 1.05 + 0.002
            if frame.split_row is not None and 10 < frame.split_row < 230:
                split_seen += 1
                # no seam: the split band reads like the rows around it
                assert abs(e.band) <= 0.005, (cam, e)
    assert split_seen >= 3


def test_summing_the_two_frames_would_leave_a_seam(synced, truth):
    # the test above has power: the plain sum of the two frames doubles the neighbours' light
    session, _ = synced
    f = truth.reference_flash(TAKE)
    with FlashReader(session, tones=truth_tones(truth)) as r:
        for cam in r.cameras(TAKE):
            cs, rs = r.sync.camera(TAKE, cam), r.sync[TAKE]
            frames, c, weight, purity = flash_weights(cs, rs, f)
            if len(frames) != 2 or not (purity < 0.9).any():
                continue
            naive = sum(r.tone(cam).linear(r._frame(TAKE, cam, k)) * (c_k > 0)[:, None, None]
                        for k, c_k in zip(frames, c))
            frame = r.image(TAKE, f, cam)
            frame.linear = naive.astype(np.float32)
            assert reference_error(frame, truth, TAKE, cam, fit_scale=False).band > 0.3
            return
    pytest.skip("no camera split the reference flash inside its rows")


def test_nominal_tone_curve_warns_and_bad_requests_say_why(synced, truth):
    session, _ = synced
    with FlashReader(session) as r:
        with pytest.warns(UserWarning, match="no radiometric calibration"):
            r.image(TAKE, 0, "cam1")
        assert r.warnings
        with pytest.raises(SyncError, match="flashes 0…"):
            r.image(TAKE, 999, "cam1")
        with pytest.raises(KeyError, match="not synchronised"):
            r.flashes("no-such-take")
