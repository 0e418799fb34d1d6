"""The stored synchronisation and ``studio sync`` from the command line."""

from __future__ import annotations

import json

import pytest

from studio.cli import main
from studio.session import Session
from studio.sync import SyncNotFoundError, SyncStoreError, load_sync
from studio.sync.store import sync_path


def test_load_sync_says_what_to_run_when_there_is_none(session_copy):
    with pytest.raises(SyncNotFoundError, match="studio sync"):
        load_sync(session_copy)


def test_stored_artifacts_round_trip(synced):
    session, run = synced
    kinds = [a for a in Session.open(session.root).manifest.artifacts if a.kind == "strobe-sync"]
    assert {a.params["recording"] for a in kinds} == set(run.recordings)
    sync = load_sync(session)
    for name, rs in run.recordings.items():
        assert sync[name].to_dict() == rs.to_dict()
        for c in sync[name].cameras.values():
            assert c.profile and session.path(c.profile).is_file()


def test_cli_syncs_one_recording_as_json(session_copy, capsys):
    assert main(["sync", str(session_copy), "--recording", "neutral", "--json", "--quiet"]) == 0
    out = json.loads(capsys.readouterr().out)
    cams = out["recordings"]["neutral"]
    assert len(cams) == 8
    for c in cams.values():
        assert c["status"] == "synced" and 0 < c["readout_s"] < c["frame_period_s"]
        assert len(c["flashes_s"]) == 8 and c["start_s"] > 0
    assert list(load_sync(session_copy).recordings) == ["neutral"]


def test_cli_table_and_bad_input(session_copy, capsys):
    assert main(["sync", str(session_copy), "--recording", "calibration-colorchecker24", "--quiet"]) == 0
    text = capsys.readouterr().out
    assert "calibration-colorchecker24" in text and "synced" in text and "period (s)" in text
    assert main(["sync", str(session_copy), "--recording", "nope", "--quiet"]) == 2
    assert "no recording named 'nope'" in capsys.readouterr().err
    # a damaged stored file is named, not silently replaced
    session_copy.joinpath(sync_path("calibration-colorchecker24")).write_text("{not json")
    with pytest.raises(SyncStoreError, match="colorchecker24"):
        load_sync(session_copy)


def test_the_same_warning_in_every_recording_is_printed_once_naming_the_recordings():
    """A camera without radiometric calibration warns in each recording; the run says it once."""
    from types import SimpleNamespace as NS

    from studio.sync.pipeline import SyncRun

    def rec(name, *extra):
        w = f"recording {name!r}, camera cam2: it has no radiometric calibration; nominal curve"
        return NS(cameras={"cam2": NS(warnings=[w, *extra]), "cam1": NS(warnings=[])})

    run = SyncRun(session=None, recordings={
        "neutral": rec("neutral"), "flush": rec("flush", "recording 'flush', camera cam2: the camera started late"),
        "chart": rec("chart")})
    assert run.warnings() == [
        "recordings 'neutral', 'flush', 'chart', camera cam2: it has no radiometric calibration; nominal curve",
        "recording 'flush', camera cam2: the camera started late"]
