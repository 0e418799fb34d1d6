"""The rig log read for synchronisation: marks and flashes per recording, device-clock wrap."""

from __future__ import annotations

import numpy as np

from studio.sync.clock import FrameClock
from studio.sync.events import WRAP_US, recording_events, recording_videos


def test_every_recording_has_its_marks_and_flashes(shoot, truth):
    from studio.session import Session

    s = Session.open(shoot.session)
    ev = recording_events(s.rig_log())
    assert set(recording_videos(s)) <= set(ev)
    for name, e in ev.items():
        if name not in truth.recordings:
            continue
        tr = truth.recordings[name]["timing"]
        np.testing.assert_allclose(e.flashes_s, truth.flash_times(name), atol=1e-6)
        # the marks rise the timer's phase after STROBE START, as the strobe's flashes do
        np.testing.assert_allclose(e.marks_s, tr["marks"], atol=1e-6)
        assert e.width_s == truth.flash_width(name) and e.period_s == tr["period_s"]
        assert abs(e.trigger_s - tr["trigger"]) < 1e-6
        t, lab = e.pulses()
        assert np.all(np.diff(t) > 0) and sorted(lab[lab >= 0]) == list(range(e.flashes_s.size))


def _run(t_us, pulses, period_ns=33_368_000):
    return [{"kind": "rx", "type": "event", "name": "STROBE ON",
             "fields": {"t": str(t_us % WRAP_US), "period_ns": str(period_ns), "width_ns": "2000000", "phase_ns": "8000"}},
            {"kind": "rx", "type": "event", "name": "STROBE OFF",
             "fields": {"t": str((t_us + pulses * period_ns // 1000) % WRAP_US), "pulses": str(pulses)}}]


def test_device_clock_wrap_is_unwrapped():
    # micros() wraps every 2³² µs (71.6 min): a take across the wrap keeps one monotone clock
    t0 = WRAP_US - 50_000  # 50 ms before the wrap
    recs = [{"kind": "take", "action": "start", "name": "late", "record": {"t": str(t0)}}]
    recs += _run(t0 + 20_000, 1) + _run(t0 + 20_000 + 83_420, 1) + _run(t0 + 200_000, 10)
    recs += [{"kind": "take", "action": "stop", "name": "late", "record": {"t": str((t0 + 900_000) % WRAP_US)}}]
    e = recording_events(recs)["late"]
    assert e.trigger_s == t0 / 1e6 and e.stop_trigger_s == (t0 + 900_000) / 1e6
    assert e.marks_s.size == 2 and e.flashes_s.size == 10
    assert np.all(np.diff(np.concatenate([e.marks_s, e.flashes_s])) > 0)
    assert e.flashes_s[0] == (t0 + 200_000 + 8) / 1e6


def test_clock_agrees_with_the_virtual_rigs_shutter(truth):
    # the fitted clock's model and the renderer's are written apart: they must agree
    tl = truth.timeline("neutral", "cam3")
    c = FrameClock(tl.start, tl.frame_period, tl.readout, tl.rows, tl.frames)
    w = truth.flash_width("neutral")
    for t in truth.flash_times("neutral")[[0, 3, -1]]:
        assert c.frames_of(t, w) == [k for k in tl.frames_touched(t, w) if tl.weights(k, t, w).any()]
        for k in c.frames_of(t, w):
            np.testing.assert_allclose(c.weights(k, t, w), tl.weights(k, t, w), atol=1e-9)
        k, y = c.split(t + w / 2)
        assert abs(y - tl.split_row(k, t, w)) < 1e-6
