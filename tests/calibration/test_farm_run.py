"""`studio run --workers 2`: the real steps on a Dask LocalCluster of two worker processes give the
meshes the local run gives, byte for byte, and a client killed with SIGKILL mid-run resumes.

The calibration tests' tiny shoot (tests/calibration/conftest.py ``shoot``), calibrated once here
by the local run; its three-flash take is reconstructed in parts of 2 (or 1) flash numbers so that
the two workers have parts to share. What is compared, and why it can be exact: every part is a
task whose inputs are files on the (here: local) shared storage, run by the same code with the
prior restarted at the part's first flash, so the worker's process, its thread count (1: numba and
OpenCV) and the order the parts finish in change nothing; the meshes and clouds must be the same
bytes, the summaries the same but for timings and absolute paths."""

from __future__ import annotations

import contextlib
import io
import json
import os
import shutil
import subprocess
import sys

import pytest

from studio.app import pipeline, pipeline_steps
from studio.cli import main

from faults_support import kill_when_recorded

VOLATILE = {"seconds", "session", "path", "cloud", "created", "at"}

# the shoot, its calibration and two reconstructions: minutes on a loaded 2-core machine (a hang
# guard, not a speed figure)
pytestmark = pytest.mark.timeout(1200)


def _strip(o):
    if isinstance(o, dict):
        return {k: _strip(v) for k, v in o.items() if k not in VOLATILE}
    if isinstance(o, list):
        return [_strip(v) for v in o]
    return o


@pytest.fixture(scope="module")
def calibrated(shoot, tmp_path_factory):
    """The shoot's session with every step before the reconstruction done by the local run."""
    root = tmp_path_factory.mktemp("farm") / "session"
    shutil.copytree(shoot.session, root)
    report = pipeline.run(None, root, until="calibrate geometric")
    assert not report.failed, report.failed
    return root


def _copy(calibrated, tmp_path, name):
    root = tmp_path / name
    shutil.copytree(calibrated, root)
    return root


def test_a_local_cluster_reconstructs_the_take_as_the_local_run_does_byte_for_byte(calibrated, tmp_path, monkeypatch):
    monkeypatch.setattr(pipeline_steps, "PART_FLASHES", 2)
    here, farm = _copy(calibrated, tmp_path, "here"), _copy(calibrated, tmp_path, "farm")
    local = pipeline.run(None, here, until="reconstruct")
    assert local.ran == [("reconstruct", "neutral")] and not local.failed
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = main(["run", str(farm), "--until", "reconstruct", "--workers", "2", "--quiet", "--json"])
    report = json.loads(out.getvalue())
    assert code == 0 and report["ran"] == [["reconstruct", "neutral"]], report["failed"]
    assert sorted(p for _s, _t, p in report["parts"]) == ["0:2", "2:4"]
    workers = {t["result"]["_worker"]["pid"] for t in report["tasks"]}
    assert os.getpid() not in workers                # the parts ran in the worker processes
    # numba kernels came from their on-disk cache: no worker compiled one for a task
    assert [t["result"]["_worker"]["compiled"] for t in report["tasks"]] == [0, 0]
    # the same files, byte for byte
    files = sorted(p.relative_to(here).as_posix() for p in (here / "reconstruction").rglob("*.ply"))
    assert len(files) == 6                            # three flashes, a mesh and a cloud each
    for rel in files:
        assert (here / rel).read_bytes() == (farm / rel).read_bytes(), rel
    for rel in ["reconstruction/neutral/summary.json", "reconstruction/neutral/parts/flash-0000-0002.json",
                "reconstruction/neutral/parts/flash-0002-0004.json"]:
        assert _strip(json.loads((here / rel).read_text())) == _strip(json.loads((farm / rel).read_text())), rel
    # the same artifacts recorded (by the client, once), and the same keys in the ledger
    def artifacts(root):
        m = json.loads((root / "session.json").read_text())
        return sorted((a["name"], a["kind"], a["path"], json.dumps(a.get("params"), sort_keys=True))
                      for a in m["artifacts"] if a["kind"] in ("flash-mesh", "flash-cloud", "reconstruction"))
    assert artifacts(here) == artifacts(farm) and len(artifacts(here)) == 7

    def keys(root):
        return {(s, j): e["key"] for s, v in json.loads((root / pipeline.LEDGER).read_text()).items() for j, e in v.items()}
    assert keys(here) == keys(farm)


_CLIENT = """
import sys
import studio.app.pipeline_steps as steps
steps.PART_FLASHES = 1
from studio.cli import main
if __name__ == "__main__":
    sys.exit(main(["run", sys.argv[1], "--until", "reconstruct", "--workers", "2", "--quiet"]))
"""


def test_a_client_killed_mid_farm_run_resumes_without_redoing_the_recorded_parts(calibrated, tmp_path, monkeypatch):
    import psutil

    monkeypatch.setattr(pipeline_steps, "PART_FLASHES", 1)
    root = _copy(calibrated, tmp_path, "killed")
    script = tmp_path / "client.py"
    script.write_text(_CLIENT)
    ledger = root / pipeline.LEDGER
    proc = subprocess.Popen([sys.executable, str(script), str(root)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    ours: list = []
    def note_children() -> None:
        nonlocal ours
        with contextlib.suppress(psutil.Error):
            ours = psutil.Process(proc.pid).children(recursive=True) or ours

    try:   # kill -9 the client once a first part is recorded (others are running on the workers)
        kill_when_recorded(proc, ledger, lambda done: done.get("reconstruct", {}).get("neutral", {}).get("parts"),
                           on_poll=note_children)
    finally:
        if proc.poll() is None:
            proc.kill()
        for child in ours:   # the killed client's worker processes (ours: started by this test)
            with contextlib.suppress(psutil.Error):
                child.kill()
    recorded = set(json.loads(ledger.read_text())["reconstruct"]["neutral"].get("parts", {}))
    states = {(s.step, s.subject): s.state for s in pipeline.status(root, "reconstruct")}
    assert set(states.values()) <= {"done", "missing"}   # never "running"
    # resumed here: the parts recorded before the kill are not done again
    report = pipeline.run(None, root, until="reconstruct")
    redone = {p for _s, _t, p in report.parts}
    assert not redone & recorded and redone | recorded == {"0:1", "1:2", "2:3"}
    assert report.ran == [("reconstruct", "neutral")] and all(s.state == "done" for s in report.final)
    summary = json.loads((root / "reconstruction" / "neutral" / "summary.json").read_text())
    assert [e["flash"] for e in summary["flashes"]] == [0, 1, 2] and all(e["triangles"] for e in summary["flashes"])
