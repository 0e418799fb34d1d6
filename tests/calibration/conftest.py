"""One small virtual shoot shared by the calibration tests (≈ 35 s on two cores): the tiny preset
with a three-flash neutral take (`studio run` reconstructs it), four frames of each chart recording, twelve flashes of each pair's
board sweep and ten of the rig-wide one (the geometric tests), and the full multispectral capture
of both charts. ``geo_synced`` is a copy with its board recordings synchronised, and
``geo_calibrated`` that copy calibrated by ``studio calibrate geometric --json`` (≈ 25 s).

Every chart × camera is measured once (``measurements``); the figures (detection success,
corner error, patch error, timings) are printed at the end of the run.
"""

from __future__ import annotations

import time
from dataclasses import replace

import pytest
from calibration_figures import FIGURES

from studio.calibration import CalibrationInputError, measure_camera
from studio.session import Session
from studio.core.charts import CHART_NAMES
from studio.synth.presets import PRESETS
from studio.synth.synthesize import synthesize
from studio.synth.truth import GroundTruth

TEST_PRESET = replace(PRESETS["tiny"], frames=3, chart_frames=4, board_frames=12, rig_board_frames=10)
CAMERAS = tuple(f"cam{i}" for i in range(1, 9))


def pytest_terminal_summary(terminalreporter):
    if not FIGURES:
        return
    terminalreporter.section("calibration measurement: measured figures")
    for key in sorted(FIGURES):
        terminalreporter.write_line(f"{key}: {FIGURES[key]}")


@pytest.fixture(scope="session")
def shoot(tmp_path_factory):
    out = tmp_path_factory.mktemp("cal-shoot")
    t = time.perf_counter()
    result = synthesize(None, out, TEST_PRESET, expressions=["neutral"], seed=3)
    FIGURES["virtual shoot (s)"] = round(time.perf_counter() - t, 1)
    return result


@pytest.fixture(scope="session")
def session(shoot) -> Session:
    return Session.open(shoot.session)


@pytest.fixture(scope="session")
def truth(shoot) -> GroundTruth:
    return GroundTruth(shoot.truth)


@pytest.fixture(scope="session")
def measurements(session):
    """(chart, camera) → ChartMeasurement, or the CalibrationInputError it raised; and timings."""
    out, seconds = {}, {}
    for name in CHART_NAMES:
        for cam in CAMERAS:
            t = time.perf_counter()
            try:
                out[name, cam] = measure_camera(session, cam, name)
            except CalibrationInputError as exc:
                out[name, cam] = exc
            seconds[name, cam] = time.perf_counter() - t
    for name in CHART_NAMES:
        ts = sorted(seconds[name, c] for c in CAMERAS)
        FIGURES[f"measure_camera {name} s per camera (median / max)"] = f"{ts[len(ts) // 2]:.2f} / {ts[-1]:.2f}"
    return out


@pytest.fixture(scope="session")
def geo_synced(shoot, tmp_path_factory) -> Session:
    """A copy of the shoot's session with its board recordings synchronised (read-only for the
    tests that share it; copy it again to damage it)."""
    import shutil

    from studio.sync import sync_session

    root = tmp_path_factory.mktemp("geo-synced") / "session"
    shutil.copytree(shoot.session, root)
    session = Session.open(root)
    t = time.perf_counter()
    sync_session(None, session, [b.recording for b in session.manifest.calibration.boards])
    FIGURES["geometric: sync of the board recordings (s)"] = round(time.perf_counter() - t, 1)
    return session


@pytest.fixture(scope="session")
def geo_calibrated(geo_synced):
    """(session, the CLI's JSON) after ``studio calibrate geometric SESSION --json``; the session
    is a further copy, so ``geo_synced`` stays uncalibrated."""
    import contextlib
    import io
    import json
    import shutil

    from studio.cli import main

    root = geo_synced.root.parent.parent / "geo-calibrated" / "session"
    shutil.copytree(geo_synced.root, root)
    out = io.StringIO()
    t = time.perf_counter()
    with contextlib.redirect_stdout(out):
        code = main(["calibrate", "geometric", str(root), "--json", "--quiet"])
    FIGURES["geometric: studio calibrate geometric (s)"] = round(time.perf_counter() - t, 1)
    assert code == 0, out.getvalue()
    return Session.open(root), json.loads(out.getvalue())


@pytest.fixture(scope="session")
def geo_views(geo_synced):
    """The corners of every camera in every board flash of ``geo_synced`` (detected once)."""
    from studio.calibration.geometric.pipeline import detect_session

    t = time.perf_counter()
    views = detect_session(None, geo_synced)
    FIGURES["geometric: corner detection, 8 cameras (s)"] = round(time.perf_counter() - t, 1)
    return views
