"""``studio sync``: put every camera's frames on the rig controller's clock, from the strobe.

Examples::

    studio sync shoot/session                        # every recording, progress bar, summary table
    studio sync shoot/session --recording anger      # one recording (the others are kept)
    studio sync shoot/session --json                 # per recording and camera: start_s,
                                                     # frame_period_s, readout_s, flashes_s

Per recording and camera: ``start_s`` (rig time of frame 0's first row), ``frame_period_s``,
``readout_s`` and the flashes the camera recorded (``flashes_s``, their rising edges), stored in
the session (``sync/``). Warnings (a camera started late or stopped early, dropped frames, missed
flashes, a recording without strobe, a damaged video) go to stderr, each naming the recording and
camera. Exit code 0 when every camera of every asked recording was synced, 1 when some were not
(their warnings say why; fits stored before for them are kept), 2 on a usage or input error.
"""

from __future__ import annotations

import json
import sys

from studio.cli import CliError

COLUMNS = [("recording", "{}"), ("camera", "{}"), ("status", "{}"), ("start_s", "{:.6f}"),
           ("start_sigma_us", "±{:.1f} µs"), ("frame_period_s", "{:.9f}"), ("readout_s", "{:.6f}"),
           ("flashes", "{}"), ("marks", "{}"), ("edges", "{}")]
TITLES = {"start_s": "start (s)", "start_sigma_us": "σ start", "frame_period_s": "period (s)",
          "readout_s": "readout (s)", "flashes": "flashes", "marks": "marks", "edges": "edges"}


def table(rows: list[dict]) -> str:
    """Plain-text summary: one line per recording and camera."""
    head = [TITLES.get(k, k) for k, _ in COLUMNS] + ["warnings"]
    lines = []
    for r in rows:
        cells = []
        for key, fmt in COLUMNS:
            v = r.get(key)
            if key == "flashes":
                cells.append(f"{v}/{r['flashes_logged']}")
            elif key == "marks":
                cells.append(f"{v}/{r['marks_logged']}")
            else:
                cells.append("—" if v is None else fmt.format(v))
        cells.append(str(len(r["warnings"])) if r["warnings"] else "")
        lines.append(cells)
    widths = [max(len(h), *(len(x[i]) for x in lines)) if lines else len(h) for i, h in enumerate(head)]
    out = ["  ".join(h.ljust(w) for h, w in zip(head, widths))]
    out += ["  ".join(x.ljust(w) for x, w in zip(line, widths)) for line in lines]
    return "\n".join(out)


def run_sync(args) -> int:
    from studio.cli.progress import run_with_progress
    from studio.session import Session, SessionError
    from studio.sync import SyncInputError, sync_session

    try:
        session = Session.open(args.session)
    except (SessionError, FileNotFoundError) as exc:
        raise CliError(str(exc)) from None
    try:
        run = run_with_progress(sync_session, session, args.recording or None, desc="sync", quiet=args.quiet)
    except SyncInputError as exc:
        raise CliError(str(exc)) from None
    rows = run.summary_rows()
    if args.json:
        out = {"session": str(session.root), "seconds": round(run.seconds, 2), "recordings": {}}
        for r in rows:
            rec = out["recordings"].setdefault(r["recording"], {})
            rec[r["camera"]] = {k: r[k] for k in ("status", "start_s", "frame_period_s", "readout_s", "flashes_s",
                                                  "start_sigma_us", "warnings")}
        json.dump(out, sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        print(table(rows))
        synced = sum(r["status"] == "synced" for r in rows)
        print(f"{synced}/{len(rows)} camera recording(s) synced in {run.seconds:.1f} s; stored in {session.root / 'sync'}")
    for w in run.warnings():
        print(f"studio sync: {w}", file=sys.stderr)
    return 0 if all(r["status"] == "synced" for r in rows) else 1


def register(sub) -> None:
    p = sub.add_parser("sync", help="synchronise the cameras from the strobe (clock fit per recording and camera)",
                       description=__doc__.split("\n\n")[0])
    p.add_argument("session", help="session folder (or its session.json)")
    p.add_argument("--recording", action="append", help="recording to sync (repeat; default: every recording)")
    p.add_argument("--json", action="store_true", help="print the fits as JSON")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run_sync)
