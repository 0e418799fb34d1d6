"""``studio synth`` and ``studio demo`` from the command line (real renders, small settings)."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from studio.cli import main
from studio.cli.demo import demo_dir, open_in_window, reusable
from studio.session import Session
from studio.synth.synthesize import synthesize

FAST = ["--frames", "2", "--expression", "neutral", "--no-calibration", "--quiet"]


def test_synth_cli(tmp_path, capsys):
    out = tmp_path / "shoot"
    assert main(["synth", "--out", str(out), *FAST, "--seed", "5", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["takes"] == ["neutral"] and summary["seed"] == 5
    s = Session.open(summary["session"])
    assert s.verify_videos() == []
    # two flashes, inside a recording that starts and ends dark (lead-in and tail)
    from studio.synth.truth import GroundTruth
    assert len(GroundTruth(out / "truth").flash_times("neutral")) == 2
    assert s.manifest.take("neutral").videos["cam8"].frames > 2
    # a second run refuses to replace it without --force, and says so
    assert main(["synth", "--out", str(out), *FAST]) == 2
    assert "--force" in capsys.readouterr().err


@pytest.mark.parametrize("args, message", [
    (["--expression", "angry"], "unknown expression 'angry'"),
    (["--filter", "no-such-filter"], "unknown filter 'no-such-filter'"),
    (["--mesh", "/no/such/head.obj"], "mesh file not found"),
    (["--frames", "0"], "--frames must be ≥ 1"),
])
def test_synth_cli_errors(tmp_path, capsys, args, message):
    out = tmp_path / "x"
    assert main(["synth", "--out", str(out), "--quiet", *args]) == 2
    assert message in capsys.readouterr().err
    assert not (out / "session").exists() and not (out / ".synth-partial").exists()


def test_demo_headless_reuses_a_valid_session(tmp_path, capsys, monkeypatch):
    folder = tmp_path / "demo"
    synthesize(None, folder, "tiny", frames=2, expressions=["neutral"], calibration=False)
    monkeypatch.setenv("STUDIO_DEMO_DIR", str(folder))
    assert demo_dir() == folder
    ok, why = reusable(folder, "tiny", 0, 2)
    assert ok, why
    assert main(["demo", "--headless", "--preset", "tiny", "--frames", "2", "--json", "--quiet"]) == 0
    captured = capsys.readouterr()
    summary = json.loads(captured.out)
    assert summary["made_now"] is False and summary["session"] == str(folder / "session")
    assert "reusing" in captured.err
    # headless means no Qt at all
    probe = ("import sys; from studio.cli import main; "
             f"rc = main(['demo', '--headless', '--dir', {str(folder)!r}, '--preset', 'tiny', '--frames', '2', "
             "'--quiet']); print(rc, 'PySide6' in sys.modules)")
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "QT_QPA_PLATFORM", "WAYLAND_DISPLAY")}
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, env=env, check=True)
    assert out.stdout.strip().splitlines()[-1] == "0 False"
    # other settings, or a damaged session, are not reused
    assert not reusable(folder, "demo", 0, None)[0]
    assert not reusable(folder, "tiny", 1, None)[0]
    (folder / "session" / "takes" / "neutral" / "cam3.mp4").unlink()
    ok, why = reusable(folder, "tiny", 0, 2)
    assert not ok and "not usable" in why and "cam3" in why


@pytest.mark.gui
def test_demo_opens_the_window_on_the_session(main_window, tmp_path):
    session = tmp_path / "demo" / "session"
    open_in_window(main_window, session)
    assert main_window.demo_session == session
    if not hasattr(main_window, "open_session"):
        assert str(session) in main_window.statusBar().currentMessage()
    assert main_window.windowTitle().endswith("demo")


def test_synth_force_never_replaces_a_real_capture_session(tmp_path, capsys):
    """Issue 14 §4: ``studio synth --force`` into a folder holding a real capture session
    deleted it. --force replaces only what the virtual rig made."""
    from studio.session import Camera, Manifest, Rig

    out = tmp_path / "shoot-day"
    rig = Rig("real rig", 29.97, [Camera("cam1", 1, 1, "left", None, "camcorder", (1920, 1080), 29.97),
                                  Camera("cam2", 2, 1, "right", "bandpass-500-600", "camcorder", (1920, 1080), 29.97)],
              [], None)
    Session.create(out / "session", Manifest("a real shoot", rig))          # source kind "capture"
    (out / "session" / "takes").mkdir()
    (out / "session" / "takes" / "precious.mp4").write_bytes(b"footage")
    before = (out / "session" / "session.json").read_bytes()
    assert main(["synth", "--out", str(out), *FAST, "--force"]) == 2
    err = capsys.readouterr().err
    assert "capture session" in err and "nothing was changed" in err
    assert (out / "session" / "session.json").read_bytes() == before
    assert (out / "session" / "takes" / "precious.mp4").read_bytes() == b"footage"
    assert not (out / "truth").exists() and not (out / ".synth-partial").exists()
    # the session folder itself given as --out: refused too (synth would nest a shoot in it)
    assert main(["synth", "--out", str(out / "session"), *FAST, "--force"]) == 2
    assert "is itself a session folder" in capsys.readouterr().err
    # --out naming a file: refused before any work
    (tmp_path / "a-file").write_text("x")
    assert main(["synth", "--out", str(tmp_path / "a-file"), *FAST]) == 2
    assert "is a file" in capsys.readouterr().err and (tmp_path / "a-file").read_text() == "x"
    # what the virtual rig made is still replaced with --force
    fake = tmp_path / "virtual"
    assert main(["synth", "--out", str(fake), *FAST]) == 0
    assert main(["synth", "--out", str(fake), *FAST, "--seed", "1", "--force"]) == 0
    capsys.readouterr()
