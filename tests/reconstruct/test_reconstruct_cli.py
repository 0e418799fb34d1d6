"""``studio reconstruct``: a flash per line, PLYs and artifacts in the session, errors that say what
to run, Ctrl-C that keeps the flashes done."""

from __future__ import annotations

import json
import shutil
import threading
import time

import pytest

from studio.app.steps import session_status
from studio.cli import main
from studio.reconstruct.artifacts import flash_artifacts
from studio.reconstruct.ply import read_cloud_ply, read_flash_ply
from studio.session import Session

TAKE = "neutral"


@pytest.fixture
def session_copy(calibrated_stereo_shoot, tmp_path):
    root = tmp_path / "session"
    shutil.copytree(calibrated_stereo_shoot / "session", root, ignore=shutil.ignore_patterns("reconstruction"))
    s = Session.open(root, check_files=False)
    s.update(lambda m: setattr(m, "artifacts", [a for a in m.artifacts if not a.kind.startswith(("flash-", "reconstruction"))]))
    return root


def test_a_flash_reconstructed_from_the_command_line(session_copy, capsys):
    code = main(["reconstruct", str(session_copy), "--take", TAKE, "--flashes", "0:1", "--quiet", "--json"])
    out = json.loads(capsys.readouterr().out)
    entry = out["takes"][0]["flashes"][0]
    assert code in (0, 1) and entry["flash"] == 0 and entry["triangles"] > 5000
    assert set(entry["points"]) == {"1", "2", "3", "4"} and set(entry["agreement_mm"]) == {"1", "2", "3", "4"}
    assert entry["seconds"]["total"] > 0
    # the mesh (mm, rig frame, take and flash in the header) and the clouds, recorded as artifacts
    s = Session.open(session_copy, check_files=False)
    arts = flash_artifacts(s.manifest)
    mesh = read_flash_ply(s.path(arts[TAKE][0]["mesh"]))
    cloud, head = read_cloud_ply(s.path(arts[TAKE][0]["cloud"]))
    assert mesh.take == TAKE and mesh.flash == 0 and mesh.n_faces == entry["triangles"]
    assert head["flash"] == 0 and len(cloud) == sum(entry["points"].values())
    # the session browser's step state follows from the manifest
    row = next(r for r in session_status(s.manifest) if r.step == "reconstruct" and r.subject == TAKE)
    assert row.state in ("done", "attention") and "1 flashes" in row.detail
    # the table
    code = main(["reconstruct", str(session_copy), "--take", TAKE, "--flashes", "1", "--quiet"])
    text = capsys.readouterr().out
    assert "pts p1" in text and "Δ p4 mm" in text and "1/1 meshes" in text
    # the second run (flash 1) merged into the take's summary: both flashes are in it
    s.reload()
    summary = json.loads((session_copy / "reconstruction" / TAKE / "summary.json").read_text())
    assert [e["flash"] for e in summary["flashes"]] == [0, 1]
    assert summary["flashes"][0]["triangles"] == entry["triangles"]
    art = next(a for a in s.manifest.artifacts if a.name == f"reconstruction-{TAKE}")
    assert art.params["flashes"] == 2
    # the thresholds the agreement was judged by are stated (exact cameras: the footprint's part only)
    assert summary["agreement_thresholds"] and all(t["calibration_mm"] == 0 for t in summary["agreement_thresholds"])
    assert set(summary["flashes"][1]["agreement_threshold_mm"]) == {"1", "2", "3", "4"}


def test_usage_errors_say_what_to_run(session_copy, tmp_path, capsys):
    assert main(["reconstruct", str(session_copy), "--take", "nope", "--quiet"]) == 2
    assert "no take 'nope'" in capsys.readouterr().err
    assert main(["reconstruct", str(session_copy), "--flashes", "x:y", "--quiet"]) == 2
    assert "flashes must look like A:B" in capsys.readouterr().err
    shutil.rmtree(session_copy / "calibration" / "geometric")
    assert main(["reconstruct", str(session_copy), "--quiet"]) == 2
    assert "run: studio calibrate geometric" in capsys.readouterr().err


def test_ctrl_c_stops_and_keeps_the_flashes_done(session_copy, capsys):
    """Ctrl-C (a KeyboardInterrupt in the main thread, as the terminal sends it) once the first
    flash is recorded: the run stops at the next pair, the recorded flash and its files stay, no
    temporary file is left."""
    import _thread

    s = Session.open(session_copy, check_files=False)
    fired = []

    def interrupt_after_first_flash():
        for _ in range(3000):
            try:
                s.reload()
            except Exception as exc:   # noqa: BLE001 (a manifest read racing a write: try again)
                fired.append(repr(exc))
            if flash_artifacts(s.manifest).get(TAKE):
                fired.append("interrupt")
                _thread.interrupt_main()
                return
            time.sleep(0.05)

    import signal

    # Python's own Ctrl-C handler, as in a terminal (a library loaded by an earlier test may have
    # installed another one in this process)
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        threading.Thread(target=interrupt_after_first_flash, daemon=True).start()
        code = main(["reconstruct", str(session_copy), "--take", TAKE, "--quiet"])
    finally:
        signal.signal(signal.SIGINT, previous)
    err = capsys.readouterr().err
    assert code == 130 and "cancelled" in err, (code, fired, err[-500:])
    s.reload()
    done = flash_artifacts(s.manifest)[TAKE]
    assert 1 <= len(done) < 5
    for f, paths in done.items():
        assert read_flash_ply(s.path(paths["mesh"])).flash == f
    leftovers = [p for p in (session_copy / "reconstruction").rglob("*") if p.is_file() and ".tmp" in p.name]
    assert leftovers == []
