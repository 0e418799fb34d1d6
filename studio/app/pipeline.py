"""The session's processing steps as a graph with content-hashed keys: run what is missing or stale.

Each :class:`Node` declares what it runs per (``camera``, ``recording``, ``session``), the files it
reads for a subject, its parameters, its code ``version`` and the nodes it comes after. A subject's
**key** is the SHA-256 of the node's name and version, its parameters, the digests of its input
files (:mod:`studio.app.digests`) and the keys of the upstream nodes — as Meshroom keys its nodes'
caches. When a step has written and recorded its outputs, the key is written to the session's
ledger (``pipeline/ledger.json``, atomically, under the session's lock). So:

- a subject is **done** when the ledger holds its current key and its outputs exist; **stale**
  when its outputs exist but its key changed (an input file, a parameter, the step's code, an
  upstream result) or was never recorded; **failed** when its last run with this key failed
  (the error is kept); **missing** otherwise;
- a changed parameter re-runs only what depends on it; an unchanged session does no work;
- killed at any moment (kill -9, power cut) nothing is ever recorded as running: a step whose
  key was not written is simply not done, and the next run does it again — finished work, whose
  key was written after its outputs, is not redone.

Where the work runs is the :class:`~studio.app.executor.Executor`'s business, not the graph's: a
step is cut into :class:`~studio.app.executor.Task` s — by default one task for all its subjects
(a step that shares work between them, or solves them jointly), with ``split`` one per subject
(:func:`each_subject`) or per part of a subject (the reconstruction's flash ranges) — and the
executor runs them in this process or on a Dask cluster (:mod:`studio.app.dask_executor`). The
graph, the keys and the ledger are this module's alone, whichever executor runs: each finished
task is recorded here, on the client, only after its outputs exist (a part of a subject as a
``parts`` entry under the subject's key, so a killed run resumes part by part; the subject itself
when its ``gather`` — on the client — has put the parts together).

The steps themselves are registered by :mod:`studio.app.pipeline_steps`; ``studio run`` and
``studio status`` (:mod:`studio.cli.run`) and the GUI drive :func:`run` and :func:`status`.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from studio.app.digests import DigestCache
from studio.app.executor import Executor, LocalExecutor, Task
from studio.engine.progress import Progress, as_progress
from studio.session.atomic import write_json_atomic
from studio.session.session import Session
from studio.session.writer import session_lock

__all__ = ["LEDGER", "Node", "NODES", "register_node", "SubjectState", "RunReport", "Scope", "order", "status", "run",
           "each_subject", "node_task"]

LEDGER = "pipeline/ledger.json"


@dataclass(frozen=True)
class Node:
    """A processing step. ``subjects(session)`` lists what it runs for; ``inputs(session, subject)``
    the session-relative files it reads; ``outputs(session, subject)`` the files it must leave;
    ``params(session)`` its parameters (JSON-able); ``run(ctx, session, subjects)`` does the work
    for those subjects and returns ``{subject: error}`` for the ones that failed (the others
    succeeded). ``version``: bump it when a code change alters the step's outputs.

    ``split(node, session, subjects, flashes)`` (optional) cuts the step into tasks (default: one task
    running ``run`` for all the subjects); ``flashes`` is the ``--flashes`` text or None (only a
    ``by_flash`` step gets one). Tasks with a ``part`` are a subject's parts: when all of them are
    done, ``gather(ctx, session, subject)`` (on the client) finishes the subject and returns its
    error or None."""

    name: str
    title: str
    per: str
    version: str
    subjects: Callable[[Session], list[str]]
    inputs: Callable[[Session, str], list[str]]
    outputs: Callable[[Session, str], list[str]]
    run: Callable[[Progress, Session, list[str]], dict[str, str]]
    params: Callable[[Session], dict] = lambda session: {}
    after: tuple[str, ...] = ()
    split: Callable[["Node", Session, list[str], str | None], list[Task]] | None = None
    gather: Callable[[Progress, Session, str], str | None] | None = None
    by_flash: bool = False


@dataclass(frozen=True)
class Scope:
    """What a run is limited to: ``take`` leaves out every other take's subjects (a take's
    recording, its reconstruction, …); ``flashes`` (``A:B``, ``N`` or ``A,B,C``; with ``take``)
    limits the ``by_flash`` steps to those flashes and stops the run after them (the steps
    downstream need whole takes)."""

    take: str | None = None
    flashes: str | None = None

    def subjects(self, session: Session, subjects: list[str]) -> list[str]:
        if self.take is None:
            return subjects
        others = {t.name for t in session.manifest.takes} - {self.take}
        return [s for s in subjects if s not in others]


NODES: dict[str, Node] = {}


def register_node(node: Node) -> Node:
    """Add (or replace) a node; its upstream nodes must be registered first."""
    missing = [a for a in node.after if a not in NODES]
    if missing:
        raise ValueError(f"step {node.name!r} comes after unknown steps {missing}")
    NODES[node.name] = node
    return node


def order(until: str | None = None, only: str | None = None) -> list[Node]:
    """Nodes in dependency order (registration order is one, enforced by :func:`register_node`):
    all, or ``until`` and what it needs, or ``only`` that one."""
    for name in (until, only):
        if name is not None and name not in NODES:
            raise KeyError(f"no step named {name!r}; steps: {', '.join(NODES)}")
    if only is not None:
        return [NODES[only]]
    if until is None:
        return list(NODES.values())
    need, todo = set(), [until]
    while todo:
        n = todo.pop()
        if n not in need:
            need.add(n)
            todo.extend(NODES[n].after)
    return [n for n in NODES.values() if n.name in need]


def node_task(ctx: Progress, session_root: str, step: str, subjects: list[str]) -> dict:
    """A step's ``run`` for ``subjects`` as a task (what a worker runs for a step without parts):
    ``{"failures": {subject: error}}``."""
    if step not in NODES:   # a worker process: the real steps are registered by importing them
        import studio.app.pipeline_steps  # noqa: F401
    session = Session.open(session_root, check_files=False)
    return {"failures": dict(NODES[step].run(ctx, session, list(subjects)))}


def _node_tasks(node: Node, session: Session, subjects: list[str]) -> list[Task]:
    outputs = tuple(p for s in subjects for p in node.outputs(session, s))
    return [Task(node.name, subjects[0] if len(subjects) == 1 else None, "", "studio.app.pipeline:node_task",
                 {"step": node.name, "subjects": list(subjects)}, outputs, float(len(subjects)))]


def each_subject(node: "Node", session: Session, subjects: list[str], flashes: str | None = None) -> list[Task]:
    """A ``split``: one task per subject (subjects independent of each other, sync's recordings)."""
    return [t for s in subjects for t in _node_tasks(node, session, [s])]


@dataclass
class SubjectState:
    """One step × subject: ``state`` done | stale | failed | missing; ``detail`` why / the error."""

    step: str
    subject: str
    state: str
    key: str
    detail: str = ""


@dataclass
class RunReport:
    """What :func:`run` did: ``ran`` (step, subject) that succeeded, ``failed`` with errors,
    ``skipped`` those already done, ``parts`` (step, subject, part) of subjects done in parts;
    ``tasks`` one dict per task run (step, subject, part, seconds from submission to its end, error,
    and its small result: a Dask worker adds ``_worker``); ``seconds`` per step; ``final`` the
    states after the run."""

    ran: list[tuple[str, str]] = field(default_factory=list)
    failed: dict[tuple[str, str], str] = field(default_factory=dict)
    skipped: list[tuple[str, str]] = field(default_factory=list)
    parts: list[tuple[str, str, str]] = field(default_factory=list)
    tasks: list[dict] = field(default_factory=list)
    seconds: dict[str, float] = field(default_factory=dict)
    final: list[SubjectState] = field(default_factory=list)


def _read_ledger(root: Path) -> dict:
    try:
        data = json.loads((root / LEDGER).read_text(encoding="utf-8"))
        return data if isinstance(data, dict) else {}
    except FileNotFoundError:
        return {}
    except (OSError, ValueError):
        # only a record of what was done: a damaged one means everything is re-checked (stale)
        return {}


def _record(root: Path, entries: dict[str, dict[str, dict]]) -> None:
    """Merge ``{step: {subject: entry}}`` into the ledger under the session's lock (re-read first:
    another process may have recorded its own steps meanwhile). An entry with ``parts`` adds them
    to the parts already recorded under the same key."""
    with session_lock(root):
        ledger = _read_ledger(root)
        for step, subjects in entries.items():
            recorded = ledger.setdefault(step, {})
            for subject, entry in subjects.items():
                old = recorded.get(subject) or {}
                if "parts" in entry and old.get("key") == entry.get("key"):
                    entry = dict(entry, parts={**old.get("parts", {}), **entry["parts"]})
                recorded[subject] = entry
        write_json_atomic(root / LEDGER, ledger)


class _Keys:
    """Subject keys of the nodes, computed once per node when first asked. Nodes run in dependency
    order, so a node's keys are computed at its turn — after its upstream steps wrote the files it
    reads — and never before."""

    def __init__(self, session: Session):
        self.session = session
        self.digests = DigestCache(session.root)
        self.keys: dict[str, dict[str, str]] = {}

    def of(self, node: Node) -> dict[str, str]:
        if node.name not in self.keys:
            upstream = {a: hashlib.sha256(json.dumps(sorted(self.of(NODES[a]).items())).encode()).hexdigest()
                        for a in node.after}
            params = node.params(self.session)
            out = {}
            for subject in node.subjects(self.session):
                files = sorted(set(node.inputs(self.session, subject)))
                blob = json.dumps({"step": node.name, "version": node.version, "subject": subject,
                                   "params": params, "upstream": upstream,
                                   "inputs": [[f, self.digests.digest(f)] for f in files]},
                                  sort_keys=True, default=str)
                out[subject] = hashlib.sha256(blob.encode()).hexdigest()
            self.keys[node.name] = out
        return self.keys[node.name]


def _states(session: Session, node: Node, keys: dict[str, str], ledger: dict) -> list[SubjectState]:
    out = []
    recorded = ledger.get(node.name, {})
    for subject, key in keys.items():
        entry = recorded.get(subject) or {}
        have = all(session.path(p).exists() for p in node.outputs(session, subject))
        if entry.get("key") == key and entry.get("state") == "done" and have:
            out.append(SubjectState(node.name, subject, "done", key, entry.get("detail", "")))
        elif entry.get("key") == key and entry.get("state") == "failed":
            out.append(SubjectState(node.name, subject, "failed", key, entry.get("error", "")))
        elif have:
            why = "its inputs, parameters or code changed" if entry.get("key") else "made outside `studio run`"
            out.append(SubjectState(node.name, subject, "stale", key, why))
        else:
            parts = len(entry.get("parts", {})) if entry.get("key") == key else 0
            out.append(SubjectState(node.name, subject, "missing", key, f"{parts} parts done" if parts else ""))
    return out


def status(session: Session | str | Path, until: str | None = None, take: str | None = None) -> list[SubjectState]:
    """Every step × subject of the session with its state (nothing is run); ``take``: that take's
    subjects and those of no take (calibrations, chart and board recordings)."""
    session = session if isinstance(session, Session) else Session.open(session, check_files=False)
    keys = _Keys(session)
    ledger = _read_ledger(session.root)
    scope = Scope(take)
    rows = [s for node in order(until) for s in _states(session, node, keys.of(node), ledger)
            if s.subject in scope.subjects(session, [s.subject])]
    keys.digests.save()
    return rows


def _now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


def _tasks_of(node: Node, session: Session, todo: list[SubjectState], ledger: dict, flashes: str | None,
              force: bool) -> list[Task]:
    """The node's tasks for the subjects to do, less the parts already recorded under the
    subject's current key whose outputs exist (a run killed half-way through a take)."""
    subjects = [s.subject for s in todo]
    tasks = node.split(node, session, subjects, flashes) if node.split else _node_tasks(node, session, subjects)
    if force:
        return tasks
    keys = {s.subject: s.key for s in todo}
    recorded = ledger.get(node.name, {})

    def finished(t: Task) -> bool:
        entry = recorded.get(t.subject) or {}
        return (bool(t.part) and entry.get("key") == keys.get(t.subject) and t.part in entry.get("parts", {})
                and all(session.path(p).exists() for p in t.outputs))

    return [t for t in tasks if not finished(t)]


def run(ctx: Progress | None, session: Session | str | Path, *, until: str | None = None,
        only: str | None = None, force: bool = False, take: str | None = None, flashes: str | None = None,
        executor: Executor | None = None) -> RunReport:
    """Engine step: run every missing, stale or failed subject of the steps (all, up to ``until``,
    or ``only`` one), in dependency order, and record each success or failure in the ledger.
    ``force`` re-runs done subjects too; ``take``/``flashes`` limit the run (:class:`Scope`).
    The tasks run on ``executor`` (default: this process, :class:`~studio.app.executor.LocalExecutor`);
    whichever it is, the ledger is written here, task by task as each finishes."""
    ctx = as_progress(ctx)
    executor = executor or LocalExecutor()
    session = session if isinstance(session, Session) else Session.open(session, check_files=False)
    scope = Scope(take, flashes)
    if flashes is not None and take is None:
        raise ValueError("--flashes needs --take: flash numbers belong to one take")
    if take is not None and take not in {t.name for t in session.manifest.takes}:
        raise KeyError(f"the session has no take {take!r} (takes: {', '.join(t.name for t in session.manifest.takes)})")
    nodes = order(until, only)
    if flashes is not None:   # the steps downstream of the flash-scoped ones need whole takes
        last = max((i for i, n in enumerate(nodes) if n.by_flash), default=-1)
        nodes = nodes[:last + 1]
    keys = _Keys(session)
    report = RunReport()
    for i, node in enumerate(nodes):
        sub = ctx.subrange(i / len(nodes), (i + 1) / len(nodes))
        ctx.check_cancel()
        ledger = _read_ledger(session.root)
        states = [s for s in _states(session, node, keys.of(node), ledger)
                  if s.subject in scope.subjects(session, [s.subject])]
        todo = [s for s in states if force or s.state != "done"]
        report.skipped += [(node.name, s.subject) for s in states if s not in todo]
        if not todo:
            continue
        sub.progress(0.0, f"{node.title}: {len(todo)} to do")
        keys.digests.save()
        t0 = time.perf_counter()
        _run_node(sub, session, node, todo, ledger, scope, force, executor, report)
        report.seconds[node.name] = time.perf_counter() - t0
    report.final = [s for s in status(session, until if only is None else only)
                    if s.subject in scope.subjects(session, [s.subject])
                    and s.step in {n.name for n in nodes}]
    return report


def _run_node(ctx: Progress, session: Session, node: Node, todo: list[SubjectState], ledger: dict, scope: Scope,
              force: bool, executor: Executor, report: RunReport) -> None:
    """One node: its tasks on the executor, each recorded as it finishes (the key is the one
    computed before the run: what the step was given); subjects in parts gathered at the end."""
    keys = {s.subject: s.key for s in todo}
    flashes = scope.flashes if node.by_flash else None
    tasks = _tasks_of(node, session, todo, ledger, flashes, force)
    parted = {s.subject for s in todo} if node.gather is not None or any(t.part for t in tasks) else set()
    failed: dict[str, str] = {}
    span = 0.9 if parted else 1.0
    t0 = time.perf_counter()
    for task, result, error in executor.map(ctx.subrange(0.0, span), str(session.root), tasks):
        report.tasks.append({"step": node.name, "subject": task.subject, "part": task.part, "error": error,
                             "seconds": round(time.perf_counter() - t0, 3), "result": result})
        if task.part:
            if error is None:
                report.parts.append((node.name, task.subject, task.part))
            entry = ({"key": keys[task.subject], "state": "partial", "parts": {task.part: _now()}} if error is None
                     else {"key": keys[task.subject], "state": "failed", "error": f"{task.part}: {error}",
                           "parts": {}, "at": _now()})
            if error is not None:
                failed[task.subject] = f"{task.part}: {error}"
            _record(session.root, {node.name: {task.subject: entry}})
            continue
        subjects = task.args.get("subjects") or [task.subject]
        failures = dict(result.get("failures", {})) if error is None else {s: error for s in subjects}
        entries = {}
        for subject in subjects:
            if subject in failures:
                entries[subject] = {"key": keys[subject], "state": "failed", "error": failures[subject], "at": _now()}
                report.failed[(node.name, subject)] = failures[subject]
            else:
                entries[subject] = {"key": keys[subject], "state": "done", "at": _now()}
                report.ran.append((node.name, subject))
        _record(session.root, {node.name: entries})
    session.reload()
    if not parted:
        return
    for k, subject in enumerate(sorted(parted)):
        if subject in failed:   # recorded again: a part that finished after the failing one wrote "partial"
            _record(session.root, {node.name: {subject: {"key": keys[subject], "state": "failed",
                                                         "error": failed[subject], "parts": {}, "at": _now()}}})
            report.failed[(node.name, subject)] = failed[subject]
            continue
        if flashes is not None:   # a flash-scoped run leaves its parts recorded; a whole run gathers them
            continue
        ctx.subrange(span + (1 - span) * k / len(parted), span + (1 - span) * (k + 1) / len(parted)).check_cancel()
        try:
            error = node.gather(ctx, session, subject) if node.gather is not None else None
        except (ValueError, FileNotFoundError, KeyError) as exc:
            error = str(exc)
        if error is None:
            _record(session.root, {node.name: {subject: {"key": keys[subject], "state": "done", "at": _now()}}})
            report.ran.append((node.name, subject))
        else:
            _record(session.root, {node.name: {subject: {"key": keys[subject], "state": "failed", "error": error,
                                                         "at": _now()}}})
            report.failed[(node.name, subject)] = error
    session.reload()
