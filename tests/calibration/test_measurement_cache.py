"""Chart and board measurements are cached in the session (studio.calibration.cache, issue 14 §1):
a second run decodes nothing (counted at PyAV's open, and with the videos made unreadable), and a
changed video or parameter is measured again."""

from __future__ import annotations

import os
import shutil

import av
import numpy as np
import pytest

from studio.calibration import measure_camera
from studio.calibration.cache import CACHE_DIR
from studio.session import Session

CHART = "colorchecker24"


@pytest.fixture
def opens(monkeypatch):
    """How many videos PyAV opened for reading (the real av.open, counted)."""
    real = av.open
    count = {"read": 0, "paths": set()}

    def counting(file, mode="r", *args, **kwargs):
        if mode == "r":
            count["read"] += 1
            count["paths"].add(str(file))
        return real(file, mode, *args, **kwargs)

    monkeypatch.setattr(av, "open", counting)
    return count


def _copy(src: Session, tmp_path) -> Session:
    root = tmp_path / "session"
    shutil.copytree(src.root, root, ignore=shutil.ignore_patterns("pipeline"))
    return Session.open(root)


def _same(a, b):
    np.testing.assert_array_equal(a.codes, b.codes)
    np.testing.assert_array_equal(a.std, b.std)
    np.testing.assert_array_equal(a.temporal_std, b.temporal_std)
    np.testing.assert_array_equal(a.n_pixels, b.n_pixels)
    assert a.flags == b.flags and a.n_frames == b.n_frames
    np.testing.assert_array_equal(a.detection.corners, b.detection.corners)
    assert a.detection.to_dict() == b.detection.to_dict()


def _chart_video(session: Session, cam: str):
    return next(c for c in session.manifest.calibration.charts if c.chart == CHART).videos[cam]


def test_a_second_chart_measurement_decodes_nothing(session, tmp_path, opens):
    s = _copy(session, tmp_path)
    first = measure_camera(s, "cam1", CHART)
    assert opens["read"] >= 1
    assert (s.root / CACHE_DIR / "chart" / f"cam1-{CHART}.npz").is_file()
    opens["read"] = 0
    video = s.path(_chart_video(s, "cam1").path)
    os.chmod(video, 0)   # unreadable: only the cache can answer
    try:
        again = measure_camera(Session.open(s.root), "cam1", CHART)
    finally:
        os.chmod(video, 0o644)
    assert opens["read"] == 0
    _same(first, again)
    # and the uncached measurement of the same footage is the same too
    _same(first, measure_camera(s, "cam1", CHART, cache=False))


def test_a_changed_parameter_or_video_is_measured_again(session, tmp_path, opens):
    s = _copy(session, tmp_path)
    full = measure_camera(s, "cam1", CHART)
    opens["read"] = 0
    two = measure_camera(s, "cam1", CHART, n_frames=2)
    assert opens["read"] >= 1 and two.n_frames == 2 != full.n_frames
    opens["read"] = 0
    # another camera's footage (same size) in cam1's file: another digest, measured again
    shutil.copy2(s.path(_chart_video(s, "cam2").path), s.path(_chart_video(s, "cam1").path))
    other = measure_camera(s, "cam1", CHART)
    assert opens["read"] >= 1
    assert not np.array_equal(other.codes, full.codes)
    _same(other, measure_camera(s, "cam1", CHART, cache=False))


def test_a_damaged_or_pickled_cache_entry_is_measured_again(session, tmp_path, opens):
    s = _copy(session, tmp_path)
    first = measure_camera(s, "cam1", CHART)
    entry = s.root / CACHE_DIR / "chart" / f"cam1-{CHART}.npz"
    with np.load(entry, allow_pickle=False) as z:
        key = str(z["__key__"])
    # an entry with the right key whose array needs unpickling: never loaded, measured again
    np.savez(entry.with_suffix(""), __key__=np.array(key), codes=np.array([{"x": 1}], dtype=object))
    opens["read"] = 0
    _same(first, measure_camera(s, "cam1", CHART))
    assert opens["read"] >= 1
    entry.write_bytes(b"not a zip file")
    opens["read"] = 0
    _same(first, measure_camera(s, "cam1", CHART))
    assert opens["read"] >= 1
    with np.load(entry, allow_pickle=False) as z:   # rewritten whole
        assert str(z["__key__"]) == key


def _same_views(a, b):
    assert a.detections.keys() == b.detections.keys() and a.sizes == b.sizes and a.notes == b.notes
    for cam in a.detections:
        assert list(a.detections[cam]) == list(b.detections[cam])
        for view, d in a.detections[cam].items():
            e = b.detections[cam][view]
            np.testing.assert_array_equal(d.ids, e.ids)
            np.testing.assert_array_equal(d.image_points, e.image_points)
            np.testing.assert_array_equal(d.object_points, e.object_points)
            assert (d.markers, d.note, d.size, d.extra) == (e.markers, e.note, e.size, e.extra)


def test_board_detections_are_cached_per_recording_and_camera(geo_synced, tmp_path, opens):
    from studio.calibration.geometric.pipeline import detect_session

    s = _copy(geo_synced, tmp_path)
    first = detect_session(None, s)
    assert opens["read"] >= 1 and sum(len(v) for v in first.detections.values()) > 0
    opens["read"] = 0
    videos = [s.path(v.path) for b in s.manifest.calibration.boards for v in b.videos.values()]
    for v in videos:
        os.chmod(v, 0)
    try:
        again = detect_session(None, Session.open(s.root))
    finally:
        for v in videos:
            os.chmod(v, 0o644)
    assert opens["read"] == 0
    _same_views(first, again)
    _same_views(first, detect_session(None, s, cache=False))


def test_another_tone_curve_detects_the_boards_again(geo_synced, tmp_path, opens):
    from studio.calibration.geometric.pipeline import detect_session
    from studio.sync.tone import CameraTone, camera_tone

    s = _copy(geo_synced, tmp_path)
    detect_session(None, s)
    tone = camera_tone(s, "cam1")
    brighter = CameraTone("cam1", np.clip(tone.lut * 1.5, 0, None).astype(np.float32), "test")
    opens["read"], opens["paths"] = 0, set()
    detect_session(None, s, tones={"cam1": brighter})
    board_videos = {str(s.path(b.videos["cam1"].path)) for b in s.manifest.calibration.boards if "cam1" in b.videos}
    # only cam1's recordings are decoded again; the other cameras come from the cache
    assert board_videos and opens["paths"] == board_videos
    opens["read"] = 0
    detect_session(None, s, tones={"cam1": brighter})
    assert opens["read"] == 0
