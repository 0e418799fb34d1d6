"""The one session writer: no lost update between threads or processes, no silent revert, busy is said.

The read-modify-write window is widened on purpose (a sleep between reading the manifest and
writing it): without the lock two writers then read the same manifest and the second write drops
the first's change — the control test shows that this does happen — and with it both land. The
tests assert what was written, never how long anything took.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from studio.engine import Engine
from studio.session import Artifact, Session, SessionError, load_manifest, save_manifest, writer
from studio.session.manifest import Take

ROOT = Path(__file__).resolve().parents[2]


def _slow_reads(monkeypatch, seconds=0.3):
    """Sleep after every manifest read of the writer: both writers are inside their window."""
    real = writer.load_manifest

    def slow(*a, **k):
        out = real(*a, **k)
        time.sleep(seconds)
        return out

    monkeypatch.setattr(writer, "load_manifest", slow)


def _artifact(session_dir: Path, name: str) -> Artifact:
    (session_dir / "derived" / f"{name}.txt").write_text(name)
    return Artifact(name, "text", f"derived/{name}.txt", step="test")


def test_naive_read_modify_write_loses_an_update(session_dir):
    """Control: the widened window really provokes the lost update when nothing serialises."""
    def naive(name):
        m, _ = load_manifest(session_dir, check_files=False)
        time.sleep(0.3)
        m.artifacts.append(_artifact(session_dir, name))
        save_manifest(session_dir, m)

    threads = [threading.Thread(target=naive, args=(n,)) for n in ("resolve-cam1", "review-cam2")]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    names = {a.name for a in load_manifest(session_dir)[0].artifacts}
    assert len(names & {"resolve-cam1", "review-cam2"}) == 1   # one update was lost


def test_two_engine_workers_both_land(session_dir, monkeypatch):
    """A re-solve and a review save at once on two engine workers (the review panel's case)."""
    _slow_reads(monkeypatch)
    engine = Engine(max_workers=2)
    jobs = [engine.submit(lambda ctx, n=n: Session.open(session_dir).add_artifact(_artifact(session_dir, n)), name=n)
            for n in ("resolve-cam1", "review-cam2")]
    for j in jobs:
        j.result(30)
    engine.shutdown()
    names = {a.name for a in load_manifest(session_dir)[0].artifacts}
    assert {"resolve-cam1", "review-cam2", "notes"} <= names


def test_an_edit_during_a_run_is_not_reverted(session_dir):
    run = Session.open(session_dir)                        # a long run opened the session
    other = Session.open(session_dir)                      # meanwhile someone records a take
    other.add_take(Take("t001", "smile", {}, 10.0, 12.0))
    run.add_artifact(_artifact(session_dir, "radiometric-cam3"))   # the run's next write
    m = load_manifest(session_dir)[0]
    assert "t001" in [t.name for t in m.takes] and "radiometric-cam3" in [a.name for a in m.artifacts]
    assert "t001" in [t.name for t in run.manifest.takes]  # the run now sees it too


def test_saving_a_stale_manifest_is_refused(session_dir):
    stale = Session.open(session_dir)
    Session.open(session_dir).add_take(Take("t002", "", {}))
    stale.manifest.name = "renamed"
    with pytest.raises(SessionError, match="changed on disk"):
        stale.save()
    assert "t002" in [t.name for t in load_manifest(session_dir)[0].takes]
    stale.reload()
    stale.manifest.name = "renamed"
    stale.save()
    assert load_manifest(session_dir)[0].name == "renamed"


CHILD = r"""
import sys, time
from pathlib import Path
from studio.session import Artifact, Session, writer
root, tag, n = Path(sys.argv[1]), sys.argv[2], int(sys.argv[3])
real = writer.load_manifest
def slow(*a, **k):
    out = real(*a, **k); time.sleep(0.02); return out
writer.load_manifest = slow
for i in range(n):
    name = f"{tag}-{i}"
    (root / "derived" / f"{name}.txt").write_text(name)
    Session.open(root).add_artifact(Artifact(name, "text", f"derived/{name}.txt", step="test"))
"""


def test_two_processes_lose_nothing(session_dir):
    procs = [subprocess.Popen([sys.executable, "-c", CHILD, str(session_dir), tag, "15"]) for tag in ("a", "b")]
    assert [p.wait(120) for p in procs] == [0, 0]
    names = {a.name for a in load_manifest(session_dir)[0].artifacts}
    assert {f"{t}-{i}" for t in "ab" for i in range(15)} <= names
    assert (session_dir / writer.LOCK_NAME).read_text() == ""   # released, and nothing left in it


HOLD = r"""
import sys, time
from studio.session import writer
with writer.session_lock(sys.argv[1]):
    print("held", flush=True)
    time.sleep(float(sys.argv[2]))
"""


def test_a_second_process_is_told_the_session_is_busy(session_dir):
    holder = subprocess.Popen([sys.executable, "-c", HOLD, str(session_dir), "60"], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(writer.SessionBusy) as info:
            writer.update(session_dir, lambda m: None, timeout=0.3)
        assert f"pid {holder.pid}" in str(info.value) and "busy" in str(info.value)
    finally:
        holder.kill()
        holder.wait()
    # the lock dies with its holder: the next writer gets it at once
    writer.update(session_dir, lambda m: setattr(m, "name", "after"), timeout=5)
    assert load_manifest(session_dir)[0].name == "after"


def test_the_lock_is_reentrant_on_its_thread(session_dir):
    with writer.session_lock(session_dir):
        Session.open(session_dir).add_artifact(_artifact(session_dir, "inner"))
    assert "inner" in {a.name for a in load_manifest(session_dir)[0].artifacts}


def test_two_calibration_runs_on_one_session_keep_all_eight(tiny_shoot, tmp_path):
    """Issue 14 §4: `studio calibrate radiometric` on cameras 1–4 and 5–8 at once, while the
    manifest is edited: all 8 artifacts, and the edit kept."""
    shutil.copytree(tiny_shoot / "session", tmp_path / "session")
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    runs = [subprocess.Popen([sys.executable, "-m", "studio", "calibrate", "radiometric", str(tmp_path),
                              *sum((["--camera", f"cam{c}"] for c in cams), []), "--quiet", "--json"],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
            for cams in ((1, 2, 3, 4), (5, 6, 7, 8))]
    Session.open(tmp_path / "session").update(lambda m: setattr(m, "name", "edited during the runs"))
    outs = [p.communicate(timeout=240) for p in runs]
    assert [p.returncode for p in runs] == [0, 0], [o[1][-2000:] for o in outs]
    m = load_manifest(tmp_path / "session")[0]
    assert sorted(a.name for a in m.artifacts if a.kind == "radiometric-calibration") == \
        [f"radiometric-cam{c}" for c in range(1, 9)]
    assert m.name == "edited during the runs"
    assert all(json.loads(o[0])["cameras"] for o in outs)
