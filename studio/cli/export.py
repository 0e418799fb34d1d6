"""``studio export``: a processed take as a USD scene (mesh over time, textures and maps as EXR
bound through UsdShade, the rig's cameras), OBJ/PLY per flash.

Examples::

    studio export shoot/session --take anger --usd anger.usdc
    studio export shoot/session                       # every processed take, into SESSION/exports/<take>/
    studio export shoot/session --take anger --usd anger.usda --no-ply --maps hemoglobin,delta_hemoglobin

Needs ``studio perfcap`` (or ``studio run``) for the take. Files: ``studio.perfcap.export_take``.
Prints a summary (``--json`` for the whole record); Ctrl-C cancels, leaving no scene behind;
exit 2 on a usage or input error.
"""

from __future__ import annotations

import json
import sys

from studio.cli import CliError


def _run(ctx, session, jobs, options):
    from studio.perfcap.export_take import export_take

    return [export_take(ctx.subrange(k / len(jobs), (k + 1) / len(jobs)), session, take, usd, options)
            for k, (take, usd) in enumerate(jobs)]


def run_export(args) -> int:
    from studio.cli import open_session_arg
    from studio.cli.progress import run_with_progress
    from studio.perfcap.export_take import EXPORT_MAPS, ExportError, ExportOptions, exportable_takes
    from studio.session import Session

    session = Session.open(open_session_arg(args.session), check_files=False)
    maps = tuple(m for m in (args.maps.split(",") if args.maps is not None else EXPORT_MAPS) if m)
    try:
        options = ExportOptions(obj=not args.no_obj, ply=not args.no_ply, maps=maps, cameras=not args.no_cameras)
    except ValueError as exc:
        raise CliError(f"--maps: {exc}") from None
    if args.take:
        takes = [args.take]
    else:
        takes = exportable_takes(session)
        if not takes:
            raise CliError(f"no take of {session.root} has a performance capture; run: studio perfcap {session.root}")
        if args.usd and len(takes) > 1:
            raise CliError(f"--usd names one file but {len(takes)} takes are processed ({', '.join(takes)}); "
                           "add --take")
    jobs = [(t, args.usd) for t in takes]
    try:
        summaries = run_with_progress(_run, session, jobs, options, desc="export", quiet=args.quiet)
    except (ExportError, KeyError, FileNotFoundError) as exc:
        raise CliError(str(exc).strip("'\"")) from None
    if args.json:
        json.dump({"session": str(session.root), "exports": summaries}, sys.stdout, indent=1, default=str)
        sys.stdout.write("\n")
        return 0
    for s in summaries:
        print(f"{s['take']}: {s['usd']}")
        print(f"  {s['flashes']} flashes (time codes {s['time_codes'][0]}–{s['time_codes'][1]} at {s['fps']:g}/s), "
              f"{s['vertices']} vertices, {s['triangles']} triangles")
        print(f"  looks (variant set 'look'): {', '.join(s['looks'])}")
        print(f"  cameras: {', '.join(s['cameras']) or 'none'}")
        print(f"  files: {s['files']}  ({s['seconds']:.1f} s)")
    return 0


def register(sub) -> None:
    p = sub.add_parser("export", help="a processed take as USD (mesh, EXR textures and maps, cameras), OBJ/PLY",
                       description="Export a take's performance capture: a time-sampled USD scene with its "
                                   "textures, chromophore maps and cameras, and OBJ/PLY meshes per flash.")
    p.add_argument("session", help="the session folder")
    p.add_argument("--take", help="one take (default: every take with a performance capture)")
    p.add_argument("--usd", help="the scene file, .usdc / .usda / .usd (default SESSION/exports/<take>/<take>.usdc); "
                                 "its textures go into <name>_files/ beside it")
    p.add_argument("--maps", help="comma-separated maps to export (default hemoglobin,melanin,delta_hemoglobin,"
                                  "relative_change,uncertainty; empty for none)")
    p.add_argument("--no-obj", action="store_true", help="no OBJ + MTL + PNG per flash")
    p.add_argument("--no-ply", action="store_true", help="no PLY per flash")
    p.add_argument("--no-cameras", action="store_true", help="leave the rig's cameras out")
    p.add_argument("--json", action="store_true", help="print the export records as JSON")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run_export)
