"""``studio reconstruct``: a mesh per flash from a session's stereo pairs (needs ``studio sync`` and
the geometric calibration).

Examples::

    studio reconstruct shoot/session                         # every synchronised take
    studio reconstruct shoot/session --take anger --flashes 10:20
    studio reconstruct shoot/session --take anger --json     # the per-flash summary as JSON

Per flash: points per pair, triangles, each pair's agreement with the others where they overlap
(median |Δ| in mm; a pair above the threshold is left out of the mesh and named), seconds. Files:
``reconstruction/<take>/flash-NNNN.ply`` (mesh in rig mm, six primaries per vertex) and
``flash-NNNN-cloud.ply`` (the pairs' clouds), recorded in the session's manifest as each flash is
done. Problems (a pair without calibration, a black or blown-out view, a camera not synchronised,
a disagreeing pair) go to stderr, each naming its pair or camera; the rest goes on. Ctrl-C stops
after the pair being matched; the flashes already written stay recorded. Exit code 0 when every
flash asked got a mesh from all its pairs, 1 when some flash or pair was skipped (see stderr), 2 on
a usage or input error.
"""

from __future__ import annotations

import json
import sys
import warnings

from studio.cli import CliError, open_session_arg


def _fmt(v, spec: str) -> str:
    return "—" if v is None else format(v, spec)


def table(summary: dict) -> str:
    """Plain-text summary of one take: one line per flash."""
    pairs = sorted({k for e in summary["flashes"] for k in e["points"]}, key=int)
    head = ["flash"] + [f"pts p{k}" for k in pairs] + ["triangles"] + [f"Δ p{k} mm" for k in pairs] + ["seconds",
                                                                                                    "problems"]
    rows = []
    for e in summary["flashes"]:
        rows.append([str(e["flash"])] + [str(e["points"].get(k, 0)) for k in pairs] + [f"{e['triangles']:,}"]
                    + [_fmt(e["agreement_mm"].get(k), ".2f") for k in pairs]
                    + [f"{e['seconds']['total']:.1f}", str(len(e["problems"])) if e["problems"] else ""])
    widths = [max(len(h), *(len(r[i]) for r in rows)) if rows else len(h) for i, h in enumerate(head)]
    out = ["  ".join(h.rjust(w) for h, w in zip(head, widths))]
    out += ["  ".join(c.rjust(w) for c, w in zip(r, widths)) for r in rows]
    return "\n".join(out)


def _incomplete(entry: dict) -> bool:
    """A flash without a mesh, or with a pair that was skipped or left out."""
    return entry["path"] is None or any(v == 0 for v in entry["points"].values())


def run_reconstruct(args) -> int:
    from studio.cli.progress import run_with_progress
    from studio.reconstruct.artifacts import flash_artifacts
    from studio.reconstruct.sources import SessionSource
    from studio.reconstruct.steps import parse_flash_range, reconstruct_session
    from studio.session import Session, SessionError

    # the source's warnings (a camera read through its nominal tone curve) are printed once each
    # below, with the command's name; not a second time by Python's warnings machinery
    warnings.filterwarnings("ignore", message=r"camera .* has no radiometric calibration", category=UserWarning)
    try:
        session = Session.open(open_session_arg(args.session), check_files=False)
        source = SessionSource(session)
    except (SessionError, FileNotFoundError, ValueError) as exc:
        raise CliError(str(exc)) from None
    try:
        takes = [args.take] if args.take else source.takes()
        if not takes:
            raise CliError(f"no take of {session.root} is synchronised; run: studio sync {session.root}")
        plan = {}
        for take in takes:
            try:
                plan[take] = parse_flash_range(args.flashes, source.flashes(take))
            except (KeyError, FileNotFoundError, ValueError) as exc:
                raise CliError(str(exc).strip("'\"")) from None
    finally:
        source.close()
    results, bad = [], False
    for take, flashes in plan.items():
        try:
            summary = run_with_progress(reconstruct_session, session, take, flashes, desc=f"reconstruct {take}",
                                        quiet=args.quiet)
        except KeyboardInterrupt:
            session.reload()
            kept = len(flash_artifacts(session.manifest, take).get(take, {}))
            print(f"studio reconstruct: cancelled; take {take!r} has {kept} flash mesh(es) recorded "
                  f"in {session.root / 'reconstruction' / take}", file=sys.stderr)
            raise
        except (FileNotFoundError, ValueError) as exc:
            raise CliError(str(exc)) from None
        results.append(summary)
        for e in summary["flashes"]:
            bad |= _incomplete(e)
            for p in e["problems"]:
                print(f"studio reconstruct: {take} flash {e['flash']}: {p}", file=sys.stderr)
        for w in summary.get("warnings", []):
            print(f"studio reconstruct: {w}", file=sys.stderr)
    if args.json:
        json.dump({"session": str(session.root), "takes": results}, sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        for summary in results:
            print(f"take {summary['take']} ({len(summary['flashes'])} flashes, voxel {summary['voxel_mm']} mm)")
            print(table(summary))
            print(f"{sum(e['path'] is not None for e in summary['flashes'])}/{len(summary['flashes'])} meshes in "
                  f"{summary['seconds']:.1f} s; written to {session.root / 'reconstruction' / summary['take']}")
    return 1 if bad else 0


def register(sub) -> None:
    p = sub.add_parser("reconstruct", help="a mesh per flash from the stereo pairs (dual-colour clouds, merged)",
                       description=__doc__.split("\n\n")[0])
    p.add_argument("session", help="session folder (or its session.json)")
    p.add_argument("--take", help="take to reconstruct (default: every synchronised take)")
    p.add_argument("--flashes", help="flashes: A:B (B excluded), N, or A,B,C (default: all)")
    p.add_argument("--json", action="store_true", help="print the per-flash summary as JSON")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run_reconstruct)
