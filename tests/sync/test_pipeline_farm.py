"""The pipeline's tasks on an executor (studio.app.executor, studio.app.dask_executor): subjects in
parts recorded one by one and resumed, a Dask cluster speaking TLS only, and what is refused.

On steps of the test's own that read and write real files (tests/sync/test_pipeline_run.py's
``graph``, plus a step done in parts); the real steps on a LocalCluster of worker processes are in
tests/calibration/test_farm_run.py."""

from __future__ import annotations

import contextlib
import io
import json
from pathlib import Path

import pytest
from test_pipeline_run import graph  # noqa: F401 (the fixture)

from studio.app import pipeline
from studio.app.executor import LocalExecutor, Task
from studio.cli import main

PART_CALLS: list = []


def part_task(ctx, session_root: str, take: str, lo: int, hi: int) -> dict:
    """A part of the test's ``frames`` step: ``out/<take>/<lo>-<hi>.txt`` from ``in/<take>.txt``
    (its lines are flashes); a file ``broken-<take>-<lo>`` in the session (a full disk, say: not an
    input of the step) makes the part fail."""
    PART_CALLS.append((take, lo, hi))
    lines = (Path(session_root) / "in" / f"{take}.txt").read_text().splitlines()[lo:hi]
    if (Path(session_root) / f"broken-{take}-{lo}").exists():
        raise ValueError(f"flashes {lo}–{hi - 1} of {take}: cannot process them")
    out = Path(session_root) / "out" / take
    out.mkdir(parents=True, exist_ok=True)
    (out / f"{lo}-{hi}.txt").write_text("".join(x.upper() + "\n" for x in lines))
    return {"lines": len(lines)}


def _parts(take_len: int, run: int = 2) -> list[tuple[int, int]]:
    return [(a, a + run) for a in range(0, take_len, run)]


@pytest.fixture
def parted(tmp_path, monkeypatch):
    """A session whose step ``frames`` (per take, ``in/<take>.txt``) runs in parts of two lines and is
    gathered into ``out/<take>.txt``."""
    from studio.session import Calibration, Camera, Manifest, Rig, Session, Take

    root = tmp_path / "s"
    rig = Rig("r", 29.97, [Camera("cam1", 1, 1, "left", None, "test", (64, 48), 29.97),
                           Camera("cam2", 2, 1, "right", "bandpass-500-600", "test", (64, 48), 29.97)], [], {})
    takes = [Take("t1", "neutral", {}, 0.0, None), Take("t2", "anger", {}, 0.0, None)]
    Session.create(root, Manifest("t", rig, takes, Calibration(), [], None, {"kind": "synthetic"}))
    (root / "in").mkdir()
    (root / "in" / "t1.txt").write_text("a\nb\nc\nd\ne\n")
    (root / "in" / "t2.txt").write_text("f\ng\n")

    def n_lines(session, take):
        return len(session.path(f"in/{take}.txt").read_text().splitlines())

    def split(node, session, takes, flashes):
        tasks = []
        for take in takes:
            for lo, hi in _parts(n_lines(session, take)):
                if flashes is not None and not any(lo <= int(f) < hi for f in flashes.split(",")):
                    continue
                tasks.append(Task(node.name, take, f"{lo}:{hi}", "test_pipeline_farm:part_task",
                                  {"take": take, "lo": lo, "hi": hi}, (f"out/{take}/{lo}-{hi}.txt",)))
        return tasks

    def gather(ctx, session, take):
        text = "".join(session.path(f"out/{take}/{lo}-{hi}.txt").read_text() for lo, hi in _parts(n_lines(session, take)))
        session.path(f"out/{take}.txt").write_text(text)
        return None

    def never(ctx, session, subjects):
        raise AssertionError("a step in parts runs through its tasks")

    monkeypatch.setattr(pipeline, "NODES", {})
    pipeline.register_node(pipeline.Node(
        "frames", "Frames", "take", "1", lambda s: ["t1", "t2"], lambda s, t: [f"in/{t}.txt"],
        lambda s, t: [f"out/{t}.txt"], never, split=split, gather=gather, by_flash=True))
    PART_CALLS.clear()
    return root


def test_a_step_in_parts_records_each_part_and_a_failed_part_is_the_only_one_redone(parted):
    root = parted
    (root / "broken-t1-2").write_text("")
    report = pipeline.run(None, root)
    assert sorted(PART_CALLS) == [("t1", 0, 2), ("t1", 2, 4), ("t1", 4, 6), ("t2", 0, 2)]
    assert report.ran == [("frames", "t2")] and (root / "out" / "t2.txt").read_text() == "F\nG\n"
    assert list(report.failed) == [("frames", "t1")] and "cannot process" in report.failed[("frames", "t1")]
    rows = {s.subject: s for s in pipeline.status(root)}
    assert rows["t1"].state == "failed" and "2:4" in rows["t1"].detail
    ledger = json.loads((root / pipeline.LEDGER).read_text())
    assert sorted(ledger["frames"]["t1"]["parts"]) == ["0:2", "4:6"]
    # fixed: the next run does the failed part only, then gathers the take
    (root / "broken-t1-2").unlink()
    PART_CALLS.clear()
    report = pipeline.run(None, root)
    assert PART_CALLS == [("t1", 2, 4)] and report.ran == [("frames", "t1")] and not report.failed
    assert (root / "out" / "t1.txt").read_text() == "A\nB\nC\nD\nE\n"
    # an input changed: the take's key changed, so all its parts run again — and only its
    (root / "in" / "t1.txt").write_text("v\nw\nx\ny\nz\n")
    PART_CALLS.clear()
    pipeline.run(None, root)
    assert sorted(PART_CALLS) == [("t1", 0, 2), ("t1", 2, 4), ("t1", 4, 6)]
    assert (root / "out" / "t1.txt").read_text() == "V\nW\nX\nY\nZ\n"


def test_a_run_killed_between_parts_resumes_with_the_parts_not_recorded(parted):
    root = parted
    # as a kill -9 after the first part: the parts the client recorded, and nothing else
    report = pipeline.run(None, root, take="t1", flashes="0")
    assert PART_CALLS == [("t1", 0, 2)] and report.parts == [("frames", "t1", "0:2")] and report.ran == []
    assert {s.subject: s.state for s in pipeline.status(root)} == {"t1": "missing", "t2": "missing"}
    assert "1 parts done" in {s.subject: s for s in pipeline.status(root)}["t1"].detail
    # a part whose output vanished is not taken as done
    (root / "out" / "t1" / "0-2.txt").unlink()
    pipeline.run(None, root, take="t1", flashes="2")
    PART_CALLS.clear()
    report = pipeline.run(None, root)
    assert sorted(PART_CALLS) == [("t1", 0, 2), ("t1", 4, 6), ("t2", 0, 2)]
    assert sorted(report.ran) == [("frames", "t1"), ("frames", "t2")]
    assert all(s.state == "done" for s in report.final)
    with pytest.raises(ValueError, match="--flashes needs --take"):
        pipeline.run(None, root, flashes="0")
    with pytest.raises(KeyError, match="no take 'nope'"):
        pipeline.run(None, root, take="nope")


# -- Dask, TLS only -------------------------------------------------------------------------------------
@pytest.fixture
def tls_cluster():
    """A TLS LocalCluster in this process (thread workers: the test's steps are visible to them),
    bound to 127.0.0.1, with throwaway certificates; and the certificates as PEM files."""
    from distributed import LocalCluster
    from distributed.security import Security

    sec = Security.temporary()
    assert sec.require_encryption
    cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=False, host="127.0.0.1",
                           protocol="tls", security=sec, dashboard_address=None)
    try:
        yield cluster, sec
    finally:
        cluster.close()


def _pem_files(sec, folder: Path) -> tuple[str, str, str]:
    """The temporary Security's CA, certificate and key written out as a user gets them from a farm."""
    paths = []
    for name, text in (("ca.pem", sec.tls_ca_file), ("cert.pem", sec.tls_client_cert), ("key.pem", sec.tls_client_key)):
        p = folder / name
        p.write_text(text)
        paths.append(str(p))
    return tuple(paths)


def test_the_graph_runs_on_a_tls_cluster_as_it_runs_here(graph, tls_cluster, tmp_path):  # noqa: F811
    import shutil

    root, calls, _params = graph
    here = tmp_path / "here"
    shutil.copytree(root, here)
    cluster, sec = tls_cluster
    assert cluster.scheduler_address.startswith("tls://127.0.0.1:")
    ca, cert, key = _pem_files(sec, tmp_path)
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = main(["run", str(root), "--scheduler", cluster.scheduler_address, "--tls-ca", ca, "--tls-cert", cert,
                     "--tls-key", key, "--quiet", "--json"])
    report = json.loads(out.getvalue())
    assert code == 0 and sorted(map(tuple, report["ran"])) == [("join", "session"), ("upper", "a"), ("upper", "b")]
    assert all(t["result"]["_worker"]["address"].startswith("tls://127.0.0.1:") for t in report["tasks"])
    pipeline.run(None, here)   # the same graph in this process
    assert (root / "joined.txt").read_text() == (here / "joined.txt").read_text() == "A!B!"
    assert json.loads((root / pipeline.LEDGER).read_text()).keys() == {"upper", "join"}


def test_plain_tcp_and_strangers_are_refused(graph, tls_cluster, tmp_path, capsys):  # noqa: F811
    from distributed import Client
    from distributed.security import Security

    root, _calls, _ = graph
    cluster, sec = tls_cluster
    tls_address = cluster.scheduler_address
    tcp_address = tls_address.replace("tls://", "tcp://")
    # the studio refuses a plain tcp:// scheduler, saying why
    assert main(["run", str(root), "--scheduler", tcp_address, "--quiet"]) == 2
    assert "unauthenticated" in capsys.readouterr().err
    # and a tls:// one without certificates
    assert main(["run", str(root), "--scheduler", tls_address, "--quiet"]) == 2
    assert "needs certificates" in capsys.readouterr().err
    # the scheduler itself: a plain-tcp client gets no connection
    with pytest.raises((OSError, TimeoutError)):
        Client(tcp_address, timeout=3)
    # encryption required: a client refuses to speak tcp:// at all
    with pytest.raises(RuntimeError, match="encrypt"):
        Client(tcp_address, security=sec, timeout=3)
    # a TLS client whose certificate the farm's CA did not sign is refused in the handshake
    with pytest.raises((OSError, TimeoutError)):
        Client(tls_address, security=Security.temporary(), timeout=3)
    # the one with the farm's certificates gets in
    with Client(tls_address, security=sec, timeout=10) as c:
        assert len(c.scheduler_info()["workers"]) == 2
    assert pipeline.status(root)[0].state == "missing"   # nothing ran for the refused ones


def test_local_executor_runs_tasks_in_order_and_names_a_failing_one(graph):  # noqa: F811
    root, _calls, _ = graph
    tasks = [Task("upper", "a", "", "test_pipeline_farm:part_task", {"take": "a", "lo": 0, "hi": 1}),
             Task("upper", "zz", "", "test_pipeline_farm:part_task", {"take": "zz", "lo": 0, "hi": 1})]
    out = list(LocalExecutor().map(None, str(root), tasks))
    assert [t.subject for t, _r, _e in out] == ["a", "zz"]
    assert out[0][1] == {"lines": 1} and out[0][2] is None
    assert "No such file" in out[1][2] and "zz.txt" in out[1][2]   # the error, recorded: the others went on
