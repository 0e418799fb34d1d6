"""One tiny virtual shoot with a neutral and an anger take (three flashes each), taken by
``studio run`` from footage to the performance capture (radiometric and geometric calibration, sync,
reconstruction, perfcap): ≈ 4–6 min on two shared cores, once per test run. Figures measured against
the truth are printed at the end (``perfcap: measured figures``)."""

from __future__ import annotations

import contextlib
import io
import json
import time
from dataclasses import replace

import pytest
from perfcap_truth import FIGURES

from studio.synth.presets import PRESETS
from studio.synth.synthesize import synthesize

PRESET = replace(PRESETS["tiny"], frames=3, chart_frames=4, board_frames=12, rig_board_frames=10)


def pytest_terminal_summary(terminalreporter):
    if FIGURES:
        terminalreporter.section("perfcap: measured figures")
        for key in sorted(FIGURES):
            terminalreporter.write_line(f"{key}: {FIGURES[key]}")


@pytest.fixture(scope="session")
def processed(tmp_path_factory):
    """(shoot, the `studio run --json` report) after every step, perfcap included."""
    from studio.cli import main

    out = tmp_path_factory.mktemp("perfcap-shoot")
    t = time.perf_counter()
    shoot = synthesize(None, out, PRESET, expressions=["neutral", "anger"], seed=3)
    FIGURES["virtual shoot (s)"] = round(time.perf_counter() - t, 1)
    t = time.perf_counter()
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        code = main(["run", str(shoot.session), "--quiet", "--json"])
    FIGURES["studio run, footage to perfcap (s)"] = round(time.perf_counter() - t, 1)
    report = json.loads(buf.getvalue())
    assert code == 0, report["failed"]
    return shoot, report
