"""``studio run SESSION`` and ``studio status SESSION``: the session's steps, run when missing or stale.

``studio run`` runs, in dependency order, every step × subject whose key (its inputs' digests,
parameters, code version and upstream results: :mod:`studio.app.pipeline`) has no finished run,
with one progress bar; an unchanged session does no work. Killed at any moment it resumes where it
stopped. Exit status: 0 when everything asked for is done, 1 when a subject failed (the summary and
``studio status`` say why), 2 on a usage error.
"""

from __future__ import annotations

import json
import sys

from studio.cli import CliError, open_session_arg
from studio.cli.progress import run_with_progress

STATE_MARK = {"done": "done", "stale": "STALE", "failed": "FAILED", "missing": "missing"}


def _table(rows) -> str:
    """Step, subject, state, detail — one line per step × subject."""
    head = ("step", "subject", "state", "detail")
    body = [(r.step, r.subject, STATE_MARK.get(r.state, r.state), r.detail[:90]) for r in rows]
    width = [max(len(str(x)) for x in col) for col in zip(head, *body)] if body else [len(h) for h in head]
    line = lambda cells: "  ".join(str(c).ljust(w) for c, w in zip(cells, width)).rstrip()
    return "\n".join([line(head), line(["-" * w for w in width])] + [line(b) for b in body])


def _json_rows(rows) -> list[dict]:
    return [{"step": r.step, "subject": r.subject, "state": r.state, "detail": r.detail} for r in rows]


def run_status(args) -> int:
    from studio.app import pipeline, pipeline_steps  # noqa: F401 (registers the steps)

    root = open_session_arg(args.session)
    try:
        rows = pipeline.status(root, args.until, take=args.take)
    except KeyError as exc:
        raise CliError(str(exc).strip("'\"")) from None
    if args.json:
        json.dump({"session": str(root), "steps": _json_rows(rows)}, sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        print(_table(rows))
        counts = {s: sum(r.state == s for r in rows) for s in ("done", "stale", "failed", "missing")}
        print(", ".join(f"{n} {s}" for s, n in counts.items() if n) or "no steps apply to this session")
    return 0 if all(r.state == "done" for r in rows) else 1


def run_run(args) -> int:
    from studio.app import pipeline, pipeline_steps  # noqa: F401 (registers the steps)

    from studio.app.dask_executor import FarmError, make_executor

    root = open_session_arg(args.session)
    try:
        pipeline.order(args.until, args.only)
    except KeyError as exc:
        raise CliError(str(exc).strip("'\"")) from None
    if args.flashes is not None and args.take is None:
        raise CliError("--flashes needs --take (flash numbers belong to one take)")
    try:
        executor = make_executor(args.workers, args.scheduler, tls_ca=args.tls_ca, tls_cert=args.tls_cert,
                                 tls_key=args.tls_key)
    except FarmError as exc:
        raise CliError(str(exc)) from None
    try:
        if not args.quiet and executor.name != "local":
            print(f"studio run: tasks on {executor.describe()}", file=sys.stderr)
        report = run_with_progress(pipeline.run, root, until=args.until, only=args.only, force=args.force,
                                   take=args.take, flashes=args.flashes, executor=executor, desc="run",
                                   quiet=args.quiet)
    except (KeyError, ValueError) as exc:   # an unknown take, a malformed --flashes
        raise CliError(str(exc).strip("'\"")) from None
    finally:
        executor.close()
    if args.json:
        json.dump({"session": str(root), "ran": [list(x) for x in report.ran], "parts": [list(x) for x in report.parts],
                   "failed": [{"step": s, "subject": j, "error": e} for (s, j), e in report.failed.items()],
                   "skipped": len(report.skipped), "seconds": report.seconds, "tasks": report.tasks,
                   "steps": _json_rows(report.final)}, sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        print(_table(report.final))
        spent = ", ".join(f"{k} {v:.1f} s" for k, v in report.seconds.items())
        if report.parts:
            print(f"parts done: {len(report.parts)} ({', '.join(f'{j} {p}' for _s, j, p in report.parts[:6])}"
                  f"{', …' if len(report.parts) > 6 else ''})")
        print(f"ran {len(report.ran)}, failed {len(report.failed)}, already done {len(report.skipped)}"
              + (f" ({spent})" if spent else " — nothing to do"))
    for (step, subject), error in report.failed.items():
        print(f"studio run: {step} {subject}: {error}", file=sys.stderr)
    return 1 if report.failed else 0


def register(sub) -> None:
    steps = "calibrate radiometric, sync"
    p = sub.add_parser("run", help="run the session's missing or stale steps (resumable; an unchanged session does nothing)",
                       description=__doc__.split("\n\n")[0])
    p.add_argument("session", help="session folder (or its session.json)")
    p.add_argument("--until", metavar="STEP", help=f"run this step and what it needs only ({steps})")
    p.add_argument("--only", metavar="STEP", help="run this one step only (its inputs as they are)")
    p.add_argument("--force", action="store_true", help="re-run subjects that are done too")
    p.add_argument("--take", metavar="T", help="this take only (and what is no take's: calibrations, chart and board recordings)")
    p.add_argument("--flashes", metavar="A:B", help="with --take: the reconstruction of these flashes only "
                   "(whole parts of 8 flash numbers); the steps after it wait for a whole run")
    p.add_argument("--workers", type=int, metavar="N", help="run the tasks on a Dask LocalCluster of N worker "
                   "processes (1 thread each, 127.0.0.1, throwaway TLS certificates)")
    p.add_argument("--scheduler", metavar="tls://HOST:8786", help="run the tasks on a Dask farm (TLS only; the "
                   "session on storage the workers share at the same path)")
    p.add_argument("--tls-ca", metavar="PEM", help="the farm's CA certificate (or the Dask config's distributed.comm.tls)")
    p.add_argument("--tls-cert", metavar="PEM", help="your client certificate")
    p.add_argument("--tls-key", metavar="PEM", help="its private key")
    p.add_argument("--json", action="store_true", help="print the run's summary as JSON")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run_run)
    s = sub.add_parser("status", help="every step's state per camera and recording: done / stale / failed / missing",
                       description="Every step × subject of the session and its state; nothing is run.")
    s.add_argument("session", help="session folder (or its session.json)")
    s.add_argument("--until", metavar="STEP", help="only this step and what it needs")
    s.add_argument("--take", metavar="T", help="this take only (and what is no take's)")
    s.add_argument("--json", action="store_true", help="print the states as JSON")
    s.set_defaults(func=run_status)
