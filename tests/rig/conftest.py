"""Fixtures for the rig tests: the real firmware built once per session and run in simavr.

When the AVR toolchain or libsimavr is missing the firmware tests skip, unless
``CI_REQUIRE_FIRMWARE=1`` (set by scripts/test, hence in CI), where a missing tool FAILS them.

Measured figures (strobe period error, jitter, round trip, fuzz counts) are collected in
``FIGURES`` and printed at the end of the run, so every CI log records them.
"""

from __future__ import annotations

import itertools
import os

import pytest
from rig_figures import FIGURES

_names = itertools.count()


def pytest_terminal_summary(terminalreporter):
    if not FIGURES:
        return
    terminalreporter.section("rig: measured figures")
    for key in sorted(FIGURES):
        terminalreporter.write_line(f"{key}: {FIGURES[key]}")


@pytest.fixture(scope="session")
def firmware_build(tmp_path_factory):
    """(elf, harness) built into a session temp folder; skip/fail when the tools are absent."""
    from studio.rig import emulator

    missing = emulator.missing_tools()
    if missing:
        msg = "firmware toolchain missing: " + ", ".join(missing)
        if os.environ.get("CI_REQUIRE_FIRMWARE") == "1":
            pytest.fail(msg + " (CI_REQUIRE_FIRMWARE=1: scripts/bootstrap must install them)")
        pytest.skip(msg)
    # laid out as $STUDIO_CACHE_DIR/firmware, so subprocesses can reuse it (see test_config_cli)
    return emulator.build(tmp_path_factory.mktemp("studio-cache") / "firmware")


@pytest.fixture
def run_firmware(firmware_build, tmp_path):
    """Factory: start the firmware in simavr; every emulator is stopped after the test."""
    from studio.rig.emulator import FirmwareEmulator

    started = []

    def start(speed: float = 1.0, pinlog: bool = True, link=None) -> FirmwareEmulator:
        emu = FirmwareEmulator(speed=speed,
                               pinlog=tmp_path / f"pins-{next(_names)}.log" if pinlog else None,
                               link=link, build_into=firmware_build.elf.parent.parent)
        started.append(emu.start())
        return emu

    yield start
    for emu in started:
        emu.stop()


@pytest.fixture
def sim_name(request):
    """A fresh sim:// device name per test (devices live for the process)."""
    from studio.rig import sim

    name = f"t{next(_names)}-{request.node.name[:30]}".replace("[", "-").replace("]", "")
    name = "".join(c if c.isalnum() or c in "-_" else "-" for c in name)
    yield name
    sim.forget(name)
