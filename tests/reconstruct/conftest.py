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
    from studio.reconstruct.truth_source import TruthSource

    return TruthSource(shoot, images="reference")


@pytest.fixture(scope="session")
def decoded_source(shoot):
    from studio.reconstruct.truth_source import TruthSource

    return TruthSource(shoot, images="decoded")


def write_true_geometry(session, truth, skip=()) -> None:
    """Store the virtual rig's true cameras as the session's geometric calibration (what the
    geometric calibration will write; the tests read truth, the pipeline only the session)."""
    from studio.calibration.geometric import CameraGeometry, save_camera_geometry

    for cid, c in truth.cameras.items():
        if cid in skip:
            continue
        save_camera_geometry(session, CameraGeometry(cid, c.K, c.dist, c.R, c.t, (c.width, c.height), rms_px=0.0,
                                                     provenance={"rig_frame": "virtual rig world",
                                                                 "source": "tests: the virtual rig's truth"}))


@pytest.fixture(scope="session")
def calibrated_shoot(shoot, tmp_path_factory):
    """A copy of the shoot (session and truth) whose session is synchronised (studio sync) and
    carries the true cameras as its geometric calibration: what SessionSource reads."""
    import shutil

    from studio.session import Session
    from studio.sync import sync_session
    from studio.synth.truth import GroundTruth

    root = tmp_path_factory.mktemp("calibrated-shoot")
    shutil.copytree(shoot / "session", root / "session")
    shutil.copytree(shoot / "truth", root / "truth")
    session = Session.open(root / "session")
    sync_session(None, session)
    write_true_geometry(session, GroundTruth(root / "truth"))
    return root
