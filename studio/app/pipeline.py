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
from studio.engine.progress import Progress, as_progress
from studio.session.atomic import write_json_atomic
from studio.session.session import Session
from studio.session.writer import session_lock

__all__ = ["LEDGER", "Node", "NODES", "register_node", "SubjectState", "RunReport", "order", "status", "run"]

LEDGER = "pipeline/ledger.json"


@dataclass(frozen=True)
class Node:
    """A processing step. ``subjects(session)`` lists what it runs for; ``inputs(session, subject)``
    the session-relative files it reads; ``outputs(session, subject)`` the files it must leave;
    ``params(session)`` its parameters (JSON-able); ``run(ctx, session, subjects)`` does the work
    for those subjects and returns ``{subject: error}`` for the ones that failed (the others
    succeeded). ``version``: bump it when a code change alters the step's outputs."""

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
    ``skipped`` those already done; ``seconds`` per step; ``final`` the states after the run."""

    ran: list[tuple[str, str]] = field(default_factory=list)
    failed: dict[tuple[str, str], str] = field(default_factory=dict)
    skipped: list[tuple[str, str]] = field(default_factory=list)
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
    another process may have recorded its own steps meanwhile)."""
    with session_lock(root):
        ledger = _read_ledger(root)
        for step, subjects in entries.items():
            ledger.setdefault(step, {}).update(subjects)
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
            out.append(SubjectState(node.name, subject, "missing", key, ""))
    return out


def status(session: Session | str | Path, until: str | None = None) -> list[SubjectState]:
    """Every step × subject of the session with its state (nothing is run)."""
    session = session if isinstance(session, Session) else Session.open(session, check_files=False)
    keys = _Keys(session)
    ledger = _read_ledger(session.root)
    rows = [s for node in order(until) for s in _states(session, node, keys.of(node), ledger)]
    keys.digests.save()
    return rows


def run(ctx: Progress | None, session: Session | str | Path, *, until: str | None = None,
        only: str | None = None, force: bool = False) -> RunReport:
    """Engine step: run every missing, stale or failed subject of the steps (all, up to ``until``,
    or ``only`` one), in dependency order, and record each success or failure in the ledger.
    ``force`` re-runs done subjects too. A step's subjects run in one call, so a step can share
    work between them (the radiometric calibration measures the light once for all cameras)."""
    ctx = as_progress(ctx)
    session = session if isinstance(session, Session) else Session.open(session, check_files=False)
    nodes = order(until, only)
    keys = _Keys(session)
    report = RunReport()
    for i, node in enumerate(nodes):
        sub = ctx.subrange(i / len(nodes), (i + 1) / len(nodes))
        ctx.check_cancel()
        states = _states(session, node, keys.of(node), _read_ledger(session.root))
        todo = [s for s in states if force or s.state != "done"]
        report.skipped += [(node.name, s.subject) for s in states if s not in todo]
        if not todo:
            continue
        sub.progress(0.0, f"{node.title}: {len(todo)} to do")
        keys.digests.save()
        t0 = time.perf_counter()
        failures = node.run(sub, session, [s.subject for s in todo])
        report.seconds[node.name] = time.perf_counter() - t0
        session.reload()
        now = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
        entries = {}
        for s in todo:   # the key is the one computed before the run: what the step was given
            if s.subject in failures:
                entries[s.subject] = {"key": s.key, "state": "failed", "error": failures[s.subject], "at": now}
                report.failed[(node.name, s.subject)] = failures[s.subject]
            else:
                entries[s.subject] = {"key": s.key, "state": "done", "at": now}
                report.ran.append((node.name, s.subject))
        _record(session.root, {node.name: entries})
    report.final = status(session, until if only is None else only)
    return report
