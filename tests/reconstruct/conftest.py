"""The reconstruction tests' virtual shoot: the session-wide fixtures of tests/conftest.py
(``stereo_shoot``: the tiny preset, one neutral take of 12 frames, ≈ 20 s on two cores;
``calibrated_stereo_shoot``: a copy synchronised, with the true cameras as its geometric
calibration), under the names these tests use."""

from __future__ import annotations

import pytest



@pytest.fixture(scope="session")
def shoot(stereo_shoot):
    return stereo_shoot


@pytest.fixture(scope="session")
def calibrated_shoot(calibrated_stereo_shoot):
    return calibrated_stereo_shoot


@pytest.fixture(scope="session")
def reference_source(shoot):
    from studio.reconstruct.truth_source import TruthSource

    return TruthSource(shoot, images="reference")


@pytest.fixture(scope="session")
def decoded_source(shoot):
    from studio.reconstruct.truth_source import TruthSource

    return TruthSource(shoot, images="decoded")
