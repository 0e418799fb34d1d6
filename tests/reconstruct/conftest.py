"""A small virtual shoot for the reconstruction tests: the tiny preset (320 × 240), one neutral
take of 12 frames (the cameras start up to 0.2 s apart: 12 frames leave several flashes that
all eight record whole), no calibration captures (≈ 20 s on two cores)."""

from __future__ import annotations

from dataclasses import replace

import pytest

from studio.synth.presets import PRESETS
from studio.synth.synthesize import synthesize

TEST_PRESET = replace(PRESETS["tiny"], frames=12)


@pytest.fixture(scope="session")
def shoot(tmp_path_factory):
    out = tmp_path_factory.mktemp("stereo-shoot")
    synthesize(None, out, TEST_PRESET, expressions=["neutral"], seed=5, calibration=False)
    return out


@pytest.fixture(scope="session")
def reference_source(shoot):
    from studio.reconstruct.sources import TruthSource

    return TruthSource(shoot, images="reference")


@pytest.fixture(scope="session")
def decoded_source(shoot):
    from studio.reconstruct.sources import TruthSource

    return TruthSource(shoot, images="decoded")
