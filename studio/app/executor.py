"""Where a step's tasks run: in this process, or on a Dask cluster — one contract for both.

:func:`studio.app.pipeline.run` cuts every step into :class:`Task` s (one per subject, one per
part of a subject, or one for all the subjects of a step that shares work between them) and hands
them to an :class:`Executor`. A task is *data*: the session folder, the dotted name of a module-level
function and small JSON-able arguments (camera ids, a take, a flash range) — never frames or
arrays. Whoever runs it imports the function and calls ``fn(ctx, session_root, **args)``; the
function opens the session from shared storage, decodes what it needs, writes its outputs
atomically and returns a small JSON-able dict. The client alone records what finished (the ledger,
the reconstruction's artifacts), and only after a task's outputs exist: see the pipeline module.

- :class:`LocalExecutor` runs the tasks one after the other in this process, with the run's
  progress and cancel passed down to each — what ``studio run`` does without ``--workers``.
- :class:`studio.app.dask_executor.DaskExecutor` submits them to a Dask cluster (a LocalCluster of
  ``--workers N`` processes on 127.0.0.1, or a TLS scheduler) and yields them as they finish.

Both yield ``(task, result, error)`` for every task, in completion order; ``error`` is the
exception's text (the task raised) or ``None``.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass, field
from typing import Iterator, Protocol

from studio.engine.progress import Progress, as_progress

__all__ = ["Task", "Executor", "LocalExecutor", "run_task", "task_error"]


@dataclass(frozen=True)
class Task:
    """One unit of work of a step. ``subject`` the step's subject it belongs to (``None`` for a
    task that runs several subjects at once: ``args["subjects"]``); ``part`` its name within the
    subject (``""`` when the task is the whole subject); ``fn`` ``"module:function"``; ``args``
    JSON-able keyword arguments; ``outputs`` the session-relative files it leaves; ``cost`` a
    relative size (flashes, say), for the progress bar."""

    step: str
    subject: str | None
    part: str
    fn: str
    args: dict = field(default_factory=dict)
    outputs: tuple[str, ...] = ()
    cost: float = 1.0

    @property
    def label(self) -> str:
        who = self.subject if self.subject is not None else ", ".join(self.args.get("subjects", []))
        return f"{self.step} {who}" + (f" [{self.part}]" if self.part else "")


def _resolve(fn: str):
    module, _, name = fn.partition(":")
    return getattr(importlib.import_module(module), name)


def task_error(exc: BaseException) -> str:
    """A task's exception as the one line the ledger keeps: the message of the studio's own
    errors (they name the camera or take and what to do), prefixed by the type for the others."""
    text = str(exc).strip()
    if isinstance(exc, (ValueError, FileNotFoundError, RuntimeError)) and text:
        return text
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def run_task(fn: str, session_root: str, args: dict, ctx: Progress | None = None) -> dict:
    """Run one task's function (what a Dask worker calls; :class:`LocalExecutor` too)."""
    result = _resolve(fn)(as_progress(ctx), session_root, **args)
    return result if isinstance(result, dict) else {}


class Executor(Protocol):
    """Runs a step's tasks; yields ``(task, result, error)`` as each finishes."""

    def map(self, ctx: Progress, session_root: str, tasks: list[Task]) -> Iterator[tuple[Task, dict, str | None]]: ...

    def close(self) -> None: ...


class LocalExecutor:
    """The tasks one after the other in this process; each gets its slice of the progress bar and
    the run's cancel (a cancelled task raises :class:`~studio.engine.jobs.Cancelled` through)."""

    name = "local"

    def map(self, ctx: Progress, session_root: str, tasks: list[Task]) -> Iterator[tuple[Task, dict, str | None]]:
        from studio.engine.jobs import Cancelled

        ctx = as_progress(ctx)
        total = sum(t.cost for t in tasks) or 1.0
        done = 0.0
        for task in tasks:
            ctx.check_cancel()
            sub = ctx.subrange(done / total, (done + task.cost) / total)
            try:
                yield task, run_task(task.fn, session_root, task.args, sub), None
            except Cancelled:
                raise
            except Exception as exc:   # a task's failure is its subject's, recorded; the others go on
                yield task, {}, task_error(exc)
            done += task.cost

    def close(self) -> None:
        pass

    def describe(self) -> str:
        return "this process"
