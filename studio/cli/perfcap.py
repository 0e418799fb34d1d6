"""``studio perfcap``: tracked meshes, two textures, chromophore maps and exports for every flash.

Examples::

    studio perfcap shoot/session                    # every take with meshes (the reference take first)
    studio perfcap shoot/session --take anger       # one take
    studio perfcap shoot/session --json             # the per-flash summaries as JSON

Stages per flash: tracking (the reference mesh moved onto the flash's surface), the clear and
filtered textures in the shared UV atlas, the chromophore maps (melanin held from the reference
take, hemoglobin, Δ hemoglobin), OBJ + MTL; per take a time-sampled USD. Files go under
``perfcap/`` in the session and are recorded as its artifacts (``studio.perfcap.artifacts``).
Needs the reconstruction (``studio run SESSION --until reconstruct``). Exit code 0 when every
flash was processed unflagged, 1 when some were flagged (their problems are printed), 2 on a
usage or input error; Ctrl-C cancels between stages, keeping the flashes done.
"""

from __future__ import annotations

import json
import sys

from studio.cli import CliError


def _takes(session, asked: str | None, reference: str) -> list[str]:
    from studio.reconstruct.artifacts import flash_artifacts

    with_meshes = list(flash_artifacts(session.manifest))
    if asked:
        if asked not in [t.name for t in session.manifest.takes]:
            raise CliError(f"the session has no take {asked!r} (takes: {', '.join(t.name for t in session.manifest.takes)})")
        return [asked]
    if not with_meshes:
        raise CliError(f"no take of {session.root} has meshes; run: studio run {session.root} --until reconstruct")
    return sorted(with_meshes, key=lambda t: (t != reference, t))


def _run_takes(ctx, session, takes, params):
    from studio.perfcap.steps import perfcap_session

    return [perfcap_session(ctx.subrange(k / len(takes), (k + 1) / len(takes)), session, t, params)
            for k, t in enumerate(takes)]


def run_perfcap(args) -> int:
    from studio.cli import open_session_arg
    from studio.cli.progress import run_with_progress
    from studio.perfcap.steps import PerfcapParams
    from studio.session import Session

    session = Session.open(open_session_arg(args.session), check_files=False)
    params = PerfcapParams(reference_take=args.reference_take)
    takes = _takes(session, args.take, params.reference_take)
    try:
        summaries = run_with_progress(_run_takes, session, takes, params, desc="perfcap", quiet=args.quiet)
    except (ValueError, KeyError, FileNotFoundError) as exc:
        raise CliError(str(exc).strip("'\"")) from None
    flagged = [(s["take"], e["flash"], p) for s in summaries for e in s["flashes"] for p in e["problems"]]
    if args.json:
        json.dump({"session": str(session.root), "takes": summaries}, sys.stdout, indent=1, default=str)
        sys.stdout.write("\n")
    else:
        print(f"{'take':<10} {'flash':>5} {'matched':>8} {'surface rms mm':>14} {'texels':>7} "
              f"{'Hb median':>9} {'ΔHb % median':>12} {'s':>5}")
        for s in summaries:
            for e in s["flashes"]:
                tr, mp = e.get("tracking", {}), e.get("maps", {})
                rms = tr.get("surface_rms_mm")
                rel = mp.get("relative_change_median")
                hb = mp.get("hemoglobin_median")
                print(f"{s['take']:<10} {e['flash']:>5} {tr.get('matched', 0):>8.1%} "
                      f"{'—' if rms is None else f'{rms:.3f}':>14} {mp.get('texels', 0):>7} "
                      f"{'—' if hb is None else f'{hb:.4f}':>9} {'—' if rel is None else f'{100 * rel:+.1f}':>12} "
                      f"{e.get('seconds', 0):>5.1f}")
            print(f"{s['take']}: USD {s['usd']}")
        for p in (x for s in summaries for x in s["problems"]):
            print(f"studio perfcap: {p}", file=sys.stderr)
    for take, f, p in flagged:
        print(f"studio perfcap: {take} flash {f}: {p}", file=sys.stderr)
    return 1 if flagged else 0


def register(sub) -> None:
    p = sub.add_parser("perfcap", help="tracked meshes, textures, chromophore maps and USD per flash",
                       description="Tracked meshes, two textures, chromophore maps and exports for every flash of a take.")
    p.add_argument("session", help="the session folder")
    p.add_argument("--take", help="one take (default: every take with meshes, the reference take first)")
    p.add_argument("--reference-take", default="neutral",
                   help="the take whose first good mesh is the reference and whose maps hold melanin (default neutral)")
    p.add_argument("--json", action="store_true", help="print the per-flash summaries as JSON")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run_perfcap)
