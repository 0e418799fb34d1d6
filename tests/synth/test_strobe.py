"""Rolling shutter under strobe: per-row flash fractions and streaming frame composition."""

from __future__ import annotations

import numpy as np
import pytest

from studio.synth.strobe import FrameComposer, ShutterTimeline, pulse_overlap

T = 1001 / 30000


def _timeline(frames=6, rows=240, start=0.0123):
    return ShutterTimeline(start, T, frames, rows, 0.85 * T, T)


def test_pulse_overlap():
    assert pulse_overlap(0.0, 1.0, 0.5, 0.2) == pytest.approx(1.0)
    assert pulse_overlap(0.0, 1.0, 0.9, 0.2) == pytest.approx(0.5)
    assert pulse_overlap(0.0, 1.0, 1.5, 0.2) == 0.0


def test_every_row_records_each_flash_exactly_once():
    tl = _timeline()
    width = 0.002
    for tf in np.arange(0.05, 0.15, 0.0071):
        total = sum(tl.weights(k, tf, width) for k in tl.frames_touched(tf, width))
        np.testing.assert_allclose(total, 1.0, atol=1e-9)


def test_flash_splits_between_consecutive_frames_with_a_ramp():
    tl = _timeline()
    width = 0.002
    k = 3
    tf = tl.frame_start(k) + 0.4 * tl.readout  # the flash fires while frame k is being read out
    upper = tl.weights(k, tf, width)
    lower = tl.weights(k - 1, tf, width)
    split = tl.split_row(k, tf, width)
    assert 0.3 * tl.rows < split < 0.5 * tl.rows
    assert upper[: int(split) - 10].min() > 1 - 1e-9 and upper[int(split) + 10:].max() == 0.0  # top of k
    assert lower[: int(split) - 10].max() == 0.0 and lower[int(split) + 10:].min() > 1 - 1e-9  # bottom of k-1
    ramp = (upper > 1e-9) & (upper < 1 - 1e-9)
    assert ramp.sum() == pytest.approx(width / tl.row_time, abs=2)  # pulse width in rows


def test_composer_streams_frames_in_order_and_sums_flashes():
    tl = _timeline(frames=5, rows=8)
    comp = FrameComposer(tl, 0.002)
    period = 0.033368
    done = []
    images = {}
    for f in range(9):
        tf = 0.0 + f * period
        img = np.full((8, 4, 3), float(f + 1), np.float32)
        images[f] = img
        done += comp.add(tf, img)
        # frames are handed over as soon as no later flash can reach them, and in order
        assert [k for k, _ in done] == list(range(len(done)))
        assert len(comp._acc) <= 3
    done += comp.finish()
    assert [k for k, _ in done] == list(range(5))
    for k, frame in done:
        expected = sum(tl.weights(k, f * period, 0.002)[:, None, None] * images[f] for f in images)
        np.testing.assert_allclose(frame, expected, rtol=1e-6)


def test_frames_after_the_strobe_stopped_are_dark():
    tl = _timeline(frames=4, rows=8)
    comp = FrameComposer(tl, 0.002)
    comp.add(0.02, np.ones((8, 4, 3), np.float32))
    frames = comp.finish()
    assert len(frames) == 4 and frames[-1][1].max() == 0.0
