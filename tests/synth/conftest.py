"""One small virtual shoot shared by the synth tests (≈ 20 s on two cores)."""

from __future__ import annotations

from dataclasses import replace

import pytest

from studio.synth.presets import PRESETS
from studio.synth.synthesize import synthesize

#: tiny, shortened: one expression take, short calibration recordings
TEST_PRESET = replace(PRESETS["tiny"], frames=8, chart_frames=3, board_frames=14)


@pytest.fixture(scope="session")
def shoot(tmp_path_factory):
    out = tmp_path_factory.mktemp("shoot")
    return synthesize(None, out, TEST_PRESET, expressions=["anger"], seed=3)
