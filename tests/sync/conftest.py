"""One small virtual shoot shared by the sync tests (rendered once, ≈ 20 s on two cores), and its
synchronisation (≈ 5 s). Seed 5: the detectors were tuned on seed 0 (/work/data/tiny) only."""

from __future__ import annotations

import shutil
import sys
from dataclasses import replace
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))

from studio.session import Session  # noqa: E402
from studio.synth.presets import PRESETS  # noqa: E402
from studio.synth.synthesize import synthesize  # noqa: E402
from studio.synth.truth import GroundTruth  # noqa: E402

#: tiny, shortened: one take, short chart and board recordings
TEST_PRESET = replace(PRESETS["tiny"], frames=8, chart_frames=3, board_frames=5)
TAKE = "neutral"


@pytest.fixture(scope="session")
def shoot(tmp_path_factory):
    out = tmp_path_factory.mktemp("sync-shoot")
    return synthesize(None, out, TEST_PRESET, expressions=[TAKE], seed=5)


@pytest.fixture(scope="session")
def truth(shoot) -> GroundTruth:
    return GroundTruth(shoot.truth)


@pytest.fixture(scope="session")
def synced(shoot, tmp_path_factory):
    """A copy of the shoot's session, synchronised (read-only for the tests that share it)."""
    from studio.sync import sync_session

    root = tmp_path_factory.mktemp("synced") / "session"
    shutil.copytree(shoot.session, root)
    session = Session.open(root)
    run = sync_session(None, session)
    return session, run


@pytest.fixture
def session_copy(shoot, tmp_path):
    """A private copy of the shoot's session, for tests that damage it."""
    root = tmp_path / "session"
    shutil.copytree(shoot.session, root)
    return root
