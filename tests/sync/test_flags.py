"""Every flag of strobe synchronisation, provoked for real: frames dropped from a real video,
a camera started late, a recording with the strobe off, a damaged video, a missed flash, light
the rig log does not explain."""

from __future__ import annotations

import numpy as np
import pytest
from footage import corrupt, dark_copy, log_with_extra_mark, log_without_mark, log_without_strobe, reencode
from sync_truth import recorded_flashes

from studio.session import Session
from studio.sync import FlashReader, load_recording_sync, sync_session

TAKE = "neutral"


def _video(root, rec, cam):
    s = Session.open(root)
    return s.path(s.manifest.take(rec).videos[cam].path)


def _strobe_frame(truth, rec, cam, flash):
    tl = truth.timeline(rec, cam)
    return max(tl.frames_touched(truth.flash_times(rec)[flash], truth.flash_width(rec)))


@pytest.mark.parametrize("keep_timestamps", [False, True], ids=["timestamps-run-on", "timestamps-gap"])
def test_a_dropped_frame_is_found_and_placed(session_copy, truth, keep_timestamps):
    cam = "cam3"
    k = _strobe_frame(truth, TAKE, cam, 4)            # a frame in the middle of the strobe
    reencode(_video(session_copy, TAKE, cam), _video(session_copy, TAKE, cam), keep=lambda i: i != k,
             keep_timestamps=keep_timestamps)
    run = sync_session(None, Session.open(session_copy), [TAKE])
    c = run.recordings[TAKE].cameras[cam]
    assert c.status == "synced" and [(d["count"]) for d in c.flags["dropped_frames"]] == [1]
    d = c.drops[0]
    # the drop lies where it was made: exactly when the timestamps tell, else between two edges
    assert d.before < k <= d.after
    if keep_timestamps:
        assert (d.before, d.after) == (k - 1, k)
    assert any("dropped 1 frame" in w for w in c.warnings)
    tl = truth.timeline(TAKE, cam)
    assert abs(c.start_s - tl.start) < 50e-6        # frame 0's clock is untouched
    # the edges after the drop are used (a period on), and no flash is placed wrongly
    assert sum(1 for e in c.edges if e.get("drop") == 1 and e["used"]) >= 1
    truth_flashes = recorded_flashes(truth, TAKE, cam)
    assert set(c.flashes) <= truth_flashes
    if keep_timestamps:
        # located exactly: only the flashes the lost frame held are lost
        lost = {f for f in truth_flashes if tl.weights(k, truth.flash_times(TAKE)[f], truth.flash_width(TAKE)).any()}
        assert lost and set(c.flashes) == truth_flashes - lost
    # the other cameras are not affected
    assert all(x.status == "synced" and "dropped_frames" not in x.flags
               for n, x in run.recordings[TAKE].cameras.items() if n != cam)


def test_a_camera_started_late(session_copy, truth):
    cam = "cam5"
    tl = truth.timeline(TAKE, cam)
    cut = _strobe_frame(truth, TAKE, cam, 0) - 1        # it starts just before the strobe: no marks
    reencode(_video(session_copy, TAKE, cam), _video(session_copy, TAKE, cam), keep=lambda i: i >= cut)
    run = sync_session(None, Session.open(session_copy), [TAKE])
    c = run.recordings[TAKE].cameras[cam]
    assert c.status == "synced"
    assert set(c.flags["late_start"]) >= {-1, -2}      # both opening sync marks
    assert any("started late" in w and "sync mark 1" in w for w in c.warnings)
    # its frame 0 is the camera's frame `cut`: the clock still lands on it
    assert abs(c.start_s - (tl.start + cut * tl.frame_period)) < 50e-6
    assert set(c.flashes) == recorded_flashes(truth, TAKE, cam, first=cut)


def test_a_camera_stopped_early_by_a_damaged_file(session_copy, truth):
    cam = "cam2"
    path = _video(session_copy, TAKE, cam)
    path.write_bytes(path.read_bytes()[: int(path.stat().st_size * 0.55)])   # the copy broke off
    run = sync_session(None, Session.open(session_copy), [TAKE])
    c = run.recordings[TAKE].cameras[cam]
    assert c.status in ("synced", "failed")
    if c.status == "synced":
        assert "early_stop" in c.flags and any("stopped early" in w for w in c.warnings)
    assert all(x.status == "synced" for n, x in run.recordings[TAKE].cameras.items() if n != cam)


def test_a_corrupt_video_is_named_and_the_earlier_fit_kept(session_copy):
    session = Session.open(session_copy)
    first = sync_session(None, session, [TAKE])
    before = first.recordings[TAKE].cameras["cam4"]
    path = _video(session_copy, TAKE, "cam4")
    path.write_bytes(b"\x00" * 1000 + path.read_bytes()[5000:5100])           # not a video any more
    run = sync_session(None, session, [TAKE])
    c = run.recordings[TAKE].cameras["cam4"]
    assert c.synced and c.start_s == before.start_s and c.flags.get("kept_previous")
    assert any("cam4" in w and "neutral" in w and "kept from" in w for w in c.warnings)
    stored = load_recording_sync(session_copy, TAKE).cameras["cam4"]
    assert stored.start_s == before.start_s
    # a video damaged in the middle: decoding stops there (or the camera fails), named
    corrupt(_video(session_copy, TAKE, "cam6"), at=0.5)
    run = sync_session(None, session, [TAKE])
    c6 = run.recordings[TAKE].cameras["cam6"]
    assert c6.status == "synced" or c6.flags.get("kept_previous")


def test_a_recording_with_the_strobe_off(session_copy):
    rec = "calibration-colorchecker24"
    session = Session.open(session_copy)
    log_without_strobe(session.path(session.manifest.rig_log), rec)
    for cam, v in next(c for c in session.manifest.calibration.charts if c.chart == "colorchecker24").videos.items():
        dark_copy(session.path(v.path), session.path(v.path))
    run = sync_session(None, Session.open(session_copy), [rec])
    for c in run.recordings[rec].cameras.values():
        assert c.status == "no-strobe" and c.flags["no_strobe"]
        assert any("no strobe flash" in w and c.camera in w and rec in w for w in c.warnings)


def test_dark_footage_although_the_strobe_ran(session_copy):
    rec = "calibration-sg140"
    session = Session.open(session_copy)
    v = next(c for c in session.manifest.calibration.charts if c.chart == "sg140").videos["cam7"]
    dark_copy(session.path(v.path), session.path(v.path))
    run = sync_session(None, session, [rec])
    c = run.recordings[rec].cameras["cam7"]
    assert c.status == "no-flashes" and c.flags["no_flashes"] == "dark"
    assert any("no flash edge" in w for w in c.warnings)
    assert run.recordings[rec].cameras["cam8"].status == "synced"


def test_a_missed_flash_and_light_the_log_does_not_explain(session_copy, truth):
    session = Session.open(session_copy)
    log = session.path(session.manifest.rig_log)
    tm = truth.recordings[TAKE]["timing"]
    # the controller reports a flash in the dark tail that never lit (a dead LED) …
    log_with_extra_mark(log, TAKE, int(round((tm["marks"][3] + 2.5 * tm["period_s"]) * 1e6)))
    # … and the log lost the first sync mark, which did light the frames
    log_without_mark(log, TAKE, 0)
    run = sync_session(None, Session.open(session_copy), [TAKE])
    for cam, c in run.recordings[TAKE].cameras.items():
        assert c.status == "synced"
        tl = truth.timeline(TAKE, cam)
        assert abs(c.start_s - tl.start) < 50e-6
        if any(p["label"] == -4 and p["status"] in ("not recorded", "partial") for p in c.pulses):
            continue  # this camera had stopped before the fake flash
        assert -4 in c.flags.get("missing", []), (cam, c.flags, c.pulses)   # the extra mark is the 4th now
        assert any("did not light" in w for w in c.warnings)
    unexplained = [c for c in run.recordings[TAKE].cameras.values() if c.flags.get("unexplained_frames")]
    assert len(unexplained) >= 6                       # the unlogged mark's frames, in most cameras
    # nothing of this changes which flashes are assembled
    assert FlashReader(session_copy).flashes(TAKE) == list(range(8))
