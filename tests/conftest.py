"""Shared fixtures. GUI tests run under the virtual X server started by scripts/test."""

from __future__ import annotations

import os

import pytest

# Outside scripts/test (e.g. an IDE run without a display) fall back to Qt's offscreen platform;
# VTK-backed widgets then need a real X server and skip themselves.
if not os.environ.get("DISPLAY") and "QT_QPA_PLATFORM" not in os.environ:
    os.environ["QT_QPA_PLATFORM"] = "offscreen"


@pytest.fixture(scope="session")
def qapp():
    """pytest-qt's application, made as the studio makes it (studio.gui.app.make_app): with the
    cyclic garbage collection on the GUI thread, so a worker never frees Qt objects."""
    from studio.gui.app import make_app

    return make_app()


@pytest.fixture(scope="session")
def stereo_shoot(tmp_path_factory):
    """The reconstruction's tiny virtual shoot (tests/stereo_shoot.py; ≈ 20 s, once per run)."""
    from stereo_shoot import render_shoot

    return render_shoot(tmp_path_factory.mktemp("stereo-shoot"))


@pytest.fixture(scope="session")
def calibrated_stereo_shoot(stereo_shoot, tmp_path_factory):
    """A copy of it, synchronised, with the true cameras as its geometric calibration."""
    from stereo_shoot import calibrate_copy

    return calibrate_copy(stereo_shoot, tmp_path_factory.mktemp("calibrated-shoot"))


@pytest.fixture(scope="session")
def reconstructed_stereo_shoot(calibrated_stereo_shoot, tmp_path_factory):
    """Another copy, with the take's first three flashes reconstructed into the session."""
    from stereo_shoot import reconstruct_copy

    return reconstruct_copy(calibrated_stereo_shoot, tmp_path_factory.mktemp("reconstructed-shoot"))


@pytest.fixture(scope="session")
def tiny_shoot(tmp_path_factory):
    """A short tiny virtual shoot with everything a shoot day has: two takes (neutral, anger) of
    three flashes, short chart and board recordings, the multispectral capture — rendered once
    per run (≈ 40 s); the ``studio synth --out`` folder (``session/``, ``truth/``). Read-only:
    copy it to change it."""
    from dataclasses import replace

    from studio.synth.presets import PRESETS
    from studio.synth.synthesize import synthesize

    out = tmp_path_factory.mktemp("tiny-shoot")
    synthesize(None, out, replace(PRESETS["tiny"], frames=3, chart_frames=3, board_frames=2), seed=2)
    return out


@pytest.fixture
def studio_settings(tmp_path):
    """A QSettings stored in a temporary INI file, so tests never touch the user's layout."""
    from PySide6.QtCore import QSettings

    return QSettings(str(tmp_path / "studio.ini"), QSettings.Format.IniFormat)


def _check_heartbeat(beat, report_only: bool = False) -> None:
    from heartbeat import REPORTS

    report = beat.stop()
    report.report_only = report_only
    REPORTS.append(report)
    bad = [] if report_only else report.failures()
    assert not bad, ("the GUI thread was held > 50 ms: "
                     + "; ".join(f"{s.kind} {s.cpu_s * 1000:.0f} ms CPU ({s.wall_s * 1000:.0f} ms wall) in {s.where}"
                                 for s in bad[:5]))


@pytest.fixture
def heartbeat(request, qtbot):
    """The GUI heartbeat (tests/heartbeat.py): fails the test if the studio held the GUI thread
    more than 50 ms at a time (busy, or waiting in studio code) while the test ran."""
    from heartbeat import Heartbeat

    from gui_support import free_closed_widgets

    free_closed_widgets(qtbot)   # earlier tests' closed windows are destroyed now, not during this one
    beat = request.node._heartbeat = Heartbeat(request.node.nodeid).start()
    yield beat
    _check_heartbeat(beat, request.node.get_closest_marker("heartbeat_report_only") is not None)


@pytest.fixture
def main_window(qtbot, studio_settings, request):
    """The real main window with every registered panel, closed (engine shut down) afterwards;
    the GUI heartbeat watches everything the test does with it."""
    from studio.gui.app import make_app
    from studio.gui.main_window import MainWindow

    make_app()
    window = MainWindow(settings=studio_settings)
    qtbot.addWidget(window)
    window.show()
    qtbot.waitExposed(window)
    qtbot.wait(50)   # the first paint belongs to opening the window, not to the test
    from gui_support import free_closed_widgets
    from heartbeat import Heartbeat

    free_closed_widgets(qtbot)   # earlier tests' closed windows are destroyed now, not during this one

    beat = window.heartbeat = request.node._heartbeat = Heartbeat(request.node.nodeid).start()
    yield window
    try:   # what the test did; quitting (engine shutdown) is not measured
        _check_heartbeat(beat, request.node.get_closest_marker("heartbeat_report_only") is not None)
    finally:
        window.close()
        from gui_support import free_closed_widgets

        free_closed_widgets(qtbot)


@pytest.hookimpl(hookwrapper=True, tryfirst=True)
def pytest_runtest_teardown(item):
    """Stop the heartbeat before pytest-qt closes the test's windows: quitting (the engine's
    shutdown waits for its jobs) is not what a test measures."""
    beat = getattr(item, "_heartbeat", None)
    if beat is not None:
        beat.stop()
    yield
    if beat is not None:
        # the closed windows of this test are cyclic garbage (tens of thousands of Qt wrappers):
        # free them now, on the GUI thread, rather than in the next test's first collection
        import gc

        gc.collect()


def pytest_terminal_summary(terminalreporter):
    try:
        from heartbeat import REPORTS
        import stall_profile
    except ImportError:
        return
    stall_profile.write_report(terminalreporter)
    if not REPORTS:
        return
    tr = terminalreporter
    tr.section("GUI heartbeat (10 ms timer; a stall = the GUI thread busy > 50 ms)")
    worst = sorted(REPORTS, key=lambda r: -r.max_cpu_s)
    tr.write_line(f"{len(REPORTS)} GUI tests, {sum(r.ticks for r in REPORTS)} ticks; worst GUI-thread time "
                  f"between ticks {worst[0].max_cpu_s * 1000:.1f} ms ({worst[0].test}); "
                  f"median over tests {sorted(r.max_cpu_s for r in REPORTS)[len(REPORTS) // 2] * 1000:.1f} ms; "
                  f"worst wall gap {max(r.max_wall_s for r in REPORTS) * 1000:.0f} ms (includes a loaded machine)")
    for r in worst[:40]:   # every GUI test of a run (worst first): the figures the README quotes
        tr.write_line(f"  {r.max_cpu_s * 1000:6.1f} ms  {r.test}{'  (measured, not yet enforced)' if getattr(r, 'report_only', False) else ''}")
    enforced = [r for r in REPORTS if not getattr(r, "report_only", False)]
    if enforced:
        tr.write_line(f"enforced tests: {len(enforced)}, worst {max(r.max_cpu_s for r in enforced) * 1000:.1f} ms")
    stalls = [(r.test, s) for r in REPORTS for s in r.stalls]
    for test, s in stalls[:20]:
        tr.write_line(f"  stall {s.owner} {s.kind} {s.cpu_s * 1000:.0f} ms CPU / {s.wall_s * 1000:.0f} ms wall in "
                      f"{s.where} ({test})")
