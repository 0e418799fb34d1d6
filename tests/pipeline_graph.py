"""A processing graph of the tests' own (shared by the pipeline and activity-panel tests): two
small steps that read and write real files of a real session, so the graph's rules — keys, states,
failures, re-runs — are exercised without the studio's minutes-long steps."""

from __future__ import annotations

from studio.app import pipeline, pipeline_steps  # noqa: F401 (the real steps register first, then are swapped out)


def make_graph(tmp_path, monkeypatch):
    """Two steps over a session's ``in/<x>.txt`` files: ``upper`` (per file) → ``join`` (one
    output of all); each appends to ``calls`` what it ran for."""
    from studio.session import Calibration, Camera, Manifest, Rig, Session

    root = tmp_path / "s"
    rig = Rig("r", 29.97, [Camera("cam1", 1, 1, "left", None, "test", (64, 48), 29.97),
                           Camera("cam2", 2, 1, "right", "bandpass-500-600", "test", (64, 48), 29.97)], [], {})
    Session.create(root, Manifest("t", rig, [], Calibration(), [], None, {"kind": "synthetic"}))
    (root / "in").mkdir()
    for x in ("a", "b"):
        (root / "in" / f"{x}.txt").write_text(x)
    calls: list = []
    params = {"suffix": "!"}

    def upper_run(ctx, session, subjects):
        calls.append(("upper", sorted(subjects)))
        failures = {}
        for x in subjects:
            text = session.path(f"in/{x}.txt").read_text()
            if text == "fail":
                failures[x] = "cannot upper 'fail'"
                continue
            session.path("up").mkdir(exist_ok=True)
            session.path(f"up/{x}.txt").write_text(text.upper() + params["suffix"])
        return failures

    def join_run(ctx, session, subjects):
        calls.append(("join", subjects))
        parts = sorted(p.read_text() for p in session.path("up").glob("*.txt"))
        session.path("joined.txt").write_text("".join(parts))
        return {}

    monkeypatch.setattr(pipeline, "NODES", {})
    pipeline.register_node(pipeline.Node(
        "upper", "Upper", "file", "1", lambda s: sorted(p.stem for p in s.path("in").glob("*.txt")),
        lambda s, x: [f"in/{x}.txt"], lambda s, x: [f"up/{x}.txt"], upper_run, lambda s: dict(params)))
    pipeline.register_node(pipeline.Node(
        "join", "Join", "session", "1", lambda s: ["session"],
        lambda s, _x: sorted(f"up/{p.name}" for p in s.path("up").glob("*.txt")),
        lambda s, _x: ["joined.txt"], join_run, after=("upper",)))
    return root, calls, params
