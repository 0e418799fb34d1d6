"""The processing graph as the activity panel shows it (issue 14 §1): every step with the states of
its subjects, counted, the steps it runs after, and what the last run did.

Qt-free, so the panel only binds: :func:`overview` and :func:`run_step` are engine steps (they
hash inputs and run work: seconds to hours), :class:`StepView` is what a row shows. The rules —
what is done, stale, failed or missing — are :mod:`studio.app.pipeline`'s, the same as
``studio status`` prints; running a step is ``studio run --only STEP [--force]``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from studio.app import pipeline
from studio.app.pipeline import RunReport, SubjectState

__all__ = ["StepView", "RunOutcome", "overview", "run_step", "report_lines", "STATES"]

#: subject states, worst first (a step shows its worst subject's)
STATES = ("failed", "stale", "missing", "done")


@dataclass
class StepView:
    """One step of the graph: ``name`` (what ``--only`` takes), ``title``, ``per`` (camera /
    recording / take …), ``after`` (the steps it needs), its ``subjects``' states."""

    name: str
    title: str
    per: str
    after: tuple[str, ...]
    subjects: list[SubjectState] = field(default_factory=list)

    @property
    def counts(self) -> dict[str, int]:
        """Subjects per state, in :data:`STATES` order, states with none left out."""
        n = {s: sum(1 for x in self.subjects if x.state == s) for s in STATES}
        return {s: k for s, k in n.items() if k}

    @property
    def state(self) -> str:
        """The worst subject's state; "empty" for a step with nothing to run for (no take yet)."""
        return next((s for s in STATES if any(x.state == s for x in self.subjects)), "empty")

    def summary(self) -> str:
        """E.g. "6 done · 2 stale" (or "nothing to do in this session")."""
        c = self.counts
        return " · ".join(f"{k} {s}" for s, k in c.items()) if c else "nothing to do in this session"


@dataclass
class RunOutcome:
    """What :func:`run_step` returns: the run's log lines and the graph after it."""

    lines: list[str]
    steps: list[StepView]
    failed: int


def overview(ctx, session_root: str | Path) -> list[StepView]:
    """Engine step: every registered step of the session at ``session_root``, in run order, with
    its subjects' states (:func:`studio.app.pipeline.status`; hashing inputs is seconds on a new
    session, then cached by size and mtime)."""
    from studio.app import pipeline_steps  # noqa: F401 — registers the studio's steps

    if ctx is not None:
        ctx.progress(0.0, "reading the processing state")
    states = pipeline.status(session_root)
    views = [StepView(n.name, n.title, n.per, tuple(n.after)) for n in pipeline.order()]
    by_name = {v.name: v for v in views}
    for s in states:
        by_name[s.step].subjects.append(s)
    return views


def report_lines(report: RunReport) -> list[str]:
    """A run's log, one line per step that did something: subjects run, failed (with the
    error), already done, and its seconds."""
    lines = []
    steps = list(dict.fromkeys([s for s, _ in report.ran] + [s for s, _ in report.failed]
                               + [s for s, _ in report.skipped]))
    for step in steps:
        ran = [x for s, x in report.ran if s == step]
        skipped = [x for s, x in report.skipped if s == step]
        secs = report.seconds.get(step)
        head = f"{step}: " + ", ".join(
            part for part in (f"{len(ran)} done ({', '.join(ran)})" if ran else "",
                              f"{len(skipped)} already done" if skipped else "") if part)
        lines.append(head.rstrip(": ") + (f" in {secs:.1f} s" if secs is not None else ""))
        lines += [f"{step}: {x} FAILED — {err}" for (s, x), err in report.failed.items() if s == step]
    return lines or ["nothing to do: every subject of the step is done"]


def run_step(ctx, session_root: str | Path, step: str, force: bool = False, *, workers: int | None = None,
             scheduler: str | None = None) -> RunOutcome:
    """Engine step: run one step (its missing, stale and failed subjects; every subject with
    ``force``) — ``studio run --only STEP [--force] [--workers N | --scheduler tls://…]`` — and
    return its log and the graph after it. With ``workers`` the tasks go to a Dask LocalCluster,
    with ``scheduler`` to a farm (TLS settings from the Dask config): the Dask client lives on
    this engine worker, so the GUI only sees the job's progress (queued to its thread by the
    bridge) and never waits. Progress and cancel are the pipeline's own; a farm that cannot be
    reached raises :class:`~studio.app.dask_executor.FarmError` naming it."""
    from studio.app import pipeline_steps  # noqa: F401
    from studio.app.dask_executor import make_executor

    executor = make_executor(workers, scheduler)
    try:
        where = [] if executor.name == "local" else [f"tasks on {executor.describe()}"]
        report = pipeline.run(ctx, session_root, only=step, force=force, executor=executor)
    finally:
        executor.close()
    return RunOutcome(where + report_lines(report), overview(None, session_root), len(report.failed))
