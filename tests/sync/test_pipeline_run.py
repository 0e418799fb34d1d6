"""`studio run` / `studio status` (studio.app.pipeline): steps keyed by their inputs, resumable.

The real steps (radiometric calibration, sync) on the sync tests' virtual shoot, and the graph's
rules on small steps of the test's own that read and write real files."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from studio.app import pipeline, pipeline_steps  # noqa: F401 (registers the real steps)
from studio.cli import main

from faults_support import kill_when_recorded


def _cli_json(*argv) -> tuple[int, dict]:
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        code = main([*argv, "--json"])
    return code, json.loads(buf.getvalue())


def test_run_does_everything_once_then_nothing_and_redoes_only_what_is_missing(shoot, tmp_path):
    root = tmp_path / "session"
    shutil.copytree(shoot.session, root)
    code, out = _cli_json("status", str(root), "--until", "sync")
    assert code == 1 and {s["state"] for s in out["steps"]} == {"missing"}
    code, out = _cli_json("run", str(root), "--quiet", "--until", "sync")
    assert code == 0, out["failed"]
    steps = {s["step"] for s in out["steps"]}
    assert steps == {"calibrate radiometric", "sync"} and all(s["state"] == "done" for s in out["steps"])
    assert len(out["ran"]) == len(out["steps"]) and out["skipped"] == 0
    # an unchanged session: nothing to do
    code, again = _cli_json("run", str(root), "--quiet", "--until", "sync")
    assert code == 0 and again["ran"] == [] and again["skipped"] == len(out["steps"])
    # a lost output is redone, and only it
    (root / "sync" / "neutral.json").unlink()
    code, st = _cli_json("status", str(root), "--until", "sync")
    assert [(s["step"], s["subject"]) for s in st["steps"] if s["state"] != "done"] == [("sync", "neutral")]
    code, redo = _cli_json("run", str(root), "--quiet", "--until", "sync")
    assert code == 0 and redo["ran"] == [["sync", "neutral"]]


def test_killed_mid_run_it_resumes_without_redoing_finished_steps(shoot, tmp_path):
    root = tmp_path / "session"
    shutil.copytree(shoot.session, root)
    ledger = root / pipeline.LEDGER
    proc = subprocess.Popen([sys.executable, "-m", "studio", "run", str(root), "--quiet", "--until", "sync"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:   # kill -9 once the first step is recorded (the sync is then running, or about to)
        kill_when_recorded(proc, ledger, lambda done: "calibrate radiometric" in done)
    finally:
        if proc.poll() is None:
            proc.kill()
    states = {(s.step, s.subject): s.state for s in pipeline.status(root, "sync")}
    assert all(v == "done" for (step, _), v in states.items() if step == "calibrate radiometric")
    assert set(states.values()) <= {"done", "missing", "stale"}   # never "running"
    report = pipeline.run(None, root, until="sync")
    assert not report.failed and all(step == "sync" for step, _ in report.ran)
    assert all(s.state == "done" for s in report.final)


# -- the graph's rules, on steps of the test's own --------------------------------------------------------
@pytest.fixture
def graph(tmp_path, monkeypatch):
    """Two steps of the test's own (tests/pipeline_graph.py): ``upper`` (per file) → ``join``."""
    from pipeline_graph import make_graph

    return make_graph(tmp_path, monkeypatch)


def test_a_changed_input_parameter_or_version_reruns_only_what_depends_on_it(graph, monkeypatch):
    root, calls, params = graph
    pipeline.run(None, root)
    assert calls == [("upper", ["a", "b"]), ("join", ["session"])]
    assert (root / "joined.txt").read_text() == "A!B!"
    calls.clear()
    assert pipeline.run(None, root).ran == [] and calls == []
    (root / "in" / "b.txt").write_text("bee")                      # one input changed
    assert {(s.step, s.subject): s.state for s in pipeline.status(root)}[("upper", "b")] == "stale"
    pipeline.run(None, root)
    assert calls == [("upper", ["b"]), ("join", ["session"])] and (root / "joined.txt").read_text() == "A!BEE!"
    calls.clear()
    params["suffix"] = "?"                                         # a parameter: every subject
    pipeline.run(None, root, until="upper")
    assert calls == [("upper", ["a", "b"])]
    calls.clear()
    node = pipeline.NODES["join"]                                  # the step's code changed
    from dataclasses import replace

    monkeypatch.setitem(pipeline.NODES, "join", replace(node, version="2"))
    pipeline.run(None, root, only="join")
    assert calls == [("join", ["session"])] and (root / "joined.txt").read_text() == "A?BEE?"


def test_a_failure_is_recorded_with_its_error_and_retried_the_next_run(graph):
    root, calls, _ = graph
    (root / "in" / "c.txt").write_text("fail")
    report = pipeline.run(None, root)
    assert report.failed == {("upper", "c"): "cannot upper 'fail'"}
    rows = {(s.step, s.subject): s for s in pipeline.status(root)}
    assert rows[("upper", "c")].state == "failed" and "cannot upper" in rows[("upper", "c")].detail
    assert rows[("upper", "a")].state == "done"
    calls.clear()
    (root / "in" / "c.txt").write_text("sea")
    pipeline.run(None, root)
    assert calls[0] == ("upper", ["c"])


def test_outputs_made_outside_the_pipeline_are_stale_and_unknown_steps_are_named(graph):
    root, _calls, _ = graph
    (root / "up").mkdir()
    (root / "up" / "a.txt").write_text("by hand")
    rows = {(s.step, s.subject): s for s in pipeline.status(root)}
    assert rows[("upper", "a")].state == "stale" and "outside" in rows[("upper", "a")].detail
    with pytest.raises(KeyError, match="no step named 'mesh'"):
        pipeline.order(until="mesh")
