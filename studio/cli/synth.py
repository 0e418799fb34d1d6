"""``studio synth``: render a synthetic capture session (the virtual rig) and its ground truth.

Examples::

    studio synth --out /tmp/shoot                      # tiny preset: 8 × 320×240, neutral + anger
    studio synth --out demo --preset demo --seed 7     # 960×540, ~2 s of every expression
    studio synth --out x --expression joy --expression fear --frames 30
    studio synth --out x --mesh my_head.obj            # any OBJ/PLY with UVs in the face layout

Writes ``OUT/session`` (what the pipeline reads) and ``OUT/truth`` (what tests measure against).
The same seed gives the same files. Ctrl-C cancels cleanly (nothing half-written is left).
"""

from __future__ import annotations

import json
import sys

from studio.cli import CliError


def _expressions(values: list[str] | None) -> list[str] | None:
    from studio.synth.expressions import EXPRESSIONS
    from studio.synth.presets import ALL_EXPRESSIONS

    if not values:
        return None
    out: list[str] = []
    for v in values:
        for name in (x.strip() for x in v.split(",")):
            if not name:
                continue
            if name == "all":
                out += [e for e in ALL_EXPRESSIONS if e not in out]
            elif name not in EXPRESSIONS:
                raise CliError(f"unknown expression {name!r}; known: {', '.join(EXPRESSIONS)} (or 'all')")
            elif name not in out:
                out.append(name)
    return out


def run_synth(args) -> int:
    from studio.cli.progress import run_with_progress
    from studio.synth.mesh_io import MeshError
    from studio.synth.synthesize import synthesize

    expressions = _expressions(args.expression)
    if args.frames is not None and args.frames < 1:
        raise CliError(f"--frames must be ≥ 1, got {args.frames}")
    try:
        result = run_with_progress(synthesize, args.out, args.preset, frames=args.frames,
                                   expressions=expressions, seed=args.seed, mesh=args.mesh,
                                   filter_name=args.filter, force=args.force,
                                   calibration=not args.no_calibration,
                                   desc=f"synth {args.preset}", quiet=args.quiet)
    except FileExistsError as exc:
        raise CliError(f"{exc}") from None
    except (MeshError, KeyError, ValueError, FileNotFoundError) as exc:
        raise CliError(str(exc).strip("'\"")) from None
    summary = {"session": str(result.session), "truth": str(result.truth), "preset": result.preset,
               "seed": result.seed, "takes": result.takes, "frames_written": result.frames_written,
               "seconds": round(result.seconds, 1)}
    if args.json:
        json.dump(summary, sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        print(f"session: {result.session}\nground truth: {result.truth}\n"
              f"{len(result.takes)} take(s) ({', '.join(result.takes)}), {result.frames_written} frames "
              f"in {result.seconds:.1f} s")
    return 0


def register(sub) -> None:
    from studio.synth.presets import PRESETS

    p = sub.add_parser("synth", help="render a synthetic session with ground truth (the virtual rig)",
                       description=__doc__.split("\n\n")[0])
    p.add_argument("--out", required=True, help="output folder (gets session/ and truth/)")
    p.add_argument("--preset", choices=sorted(PRESETS), default="tiny",
                   help="tiny (tests, 320×240), demo (960×540), hd (1920×1080); default tiny")
    p.add_argument("--frames", type=int, help="frames per take (default: the preset's)")
    p.add_argument("--expression", action="append", metavar="NAME",
                   help="a take to film (repeat, or comma-separate; 'all'); default: the preset's")
    p.add_argument("--seed", type=int, default=0, help="the virtual subject and rig (default 0)")
    p.add_argument("--mesh", help="OBJ/PLY head mesh with UVs instead of the procedural head")
    p.add_argument("--filter", help="filter of the right cameras: a built-in name (resources/filters) or a CSV (default: the studio's default, bandpass-500-600)")
    p.add_argument("--no-calibration", action="store_true",
                   help="skip the chart, board and multispectral captures")
    p.add_argument("--force", action="store_true", help="replace an existing synthetic session in OUT")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=run_synth)
