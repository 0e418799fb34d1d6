"""A take's summary.json holds every flash reconstructed, whichever run made it: merged per flash,
atomically, under the session writer's lock; a damaged file is kept aside, not lost."""

from __future__ import annotations

import json
import threading

from studio.reconstruct.steps import merge_summary
from studio.session.writer import session_lock


def _run(take: str, flashes: list[int], tag: str) -> dict:
    return {"take": take, "voxel_mm": 0.7, "problems": [], "seconds": 1.0, "run": tag,
            "flashes": [{"flash": f, "triangles": 100 + f, "problems": [], "run": tag} for f in flashes]}


def test_runs_over_other_flashes_are_merged_and_a_rerun_replaces_its_flashes(tmp_path):
    path = tmp_path / "neutral" / "summary.json"
    merge_summary(path, _run("neutral", [3, 4], "a"))
    merged = merge_summary(path, _run("neutral", [0, 1], "b"))
    on_disk = json.loads(path.read_text())
    assert on_disk == merged
    assert [e["flash"] for e in on_disk["flashes"]] == [0, 1, 3, 4]
    assert [e["run"] for e in on_disk["flashes"]] == ["b", "b", "a", "a"]
    assert on_disk["run"] == "b"                      # the run's own fields: the latest run's
    merge_summary(path, _run("neutral", [1, 3], "c"))
    on_disk = json.loads(path.read_text())
    assert [(e["flash"], e["run"]) for e in on_disk["flashes"]] == [(0, "b"), (1, "c"), (3, "c"), (4, "a")]
    assert sorted(p.name for p in path.parent.iterdir()) == ["summary.json"]   # no temporary left


def test_a_damaged_summary_is_kept_aside_and_named(tmp_path):
    path = tmp_path / "anger" / "summary.json"
    path.parent.mkdir()
    path.write_text('{"take": "anger", "flashes": [{"flash": 2, ')          # cut off mid-write by another tool
    run = _run("anger", [5], "a")
    merged = merge_summary(path, run)
    assert [e["flash"] for e in merged["flashes"]] == [5]
    aside = path.with_name("summary.json.unreadable")
    assert aside.read_text().startswith('{"take": "anger"')
    assert any("unreadable" in p and "summary.json.unreadable" in p for p in merged["problems"])
    # the run's later merges keep saying so
    run["flashes"].append({"flash": 6, "triangles": 1, "problems": []})
    again = merge_summary(path, run)
    assert [e["flash"] for e in again["flashes"]] == [5, 6] and any("unreadable" in p for p in again["problems"])
    # a summary of another take is not merged into
    other = tmp_path / "x.json"
    other.write_text(json.dumps(_run("neutral", [1], "n")))
    assert [e["flash"] for e in merge_summary(other, _run("anger", [2], "a"))["flashes"]] == [2]
    assert other.with_name("x.json.unreadable").exists()


def test_two_writers_at_once_both_land(tmp_path):
    """Two runs over different flashes of a take (two engine workers) merging under the session
    writer's lock: every flash of both ends in the file."""
    (tmp_path / "reconstruction").mkdir()
    path = tmp_path / "reconstruction" / "neutral" / "summary.json"
    errors = []

    def worker(flashes, tag):
        try:
            run = _run("neutral", [], tag)
            for f in flashes:
                run["flashes"].append({"flash": f, "triangles": f, "problems": []})
                merge_summary(path, run, lambda: session_lock(tmp_path))
        except Exception as exc:  # noqa: BLE001 — reported below
            errors.append(exc)

    threads = [threading.Thread(target=worker, args=(range(0, 40, 2), "even")),
               threading.Thread(target=worker, args=(range(1, 40, 2), "odd"))]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors
    assert [e["flash"] for e in json.loads(path.read_text())["flashes"]] == list(range(40))
