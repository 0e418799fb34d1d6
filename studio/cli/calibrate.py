"""``studio calibrate``: calibrate a session's cameras, and record a supervisor's review.

Examples::

    studio calibrate radiometric shoot/session                 # every camera, progress bar, table
    studio calibrate radiometric shoot/session --camera cam3   # one camera (others untouched)
    studio calibrate radiometric shoot/session --json          # the summary as JSON
    studio calibrate review shoot/session cam3 --accept --reviewer sam --note "chart re-lit"
    studio calibrate geometric shoot/session                   # K, distortion, R, t of every camera
    studio calibrate geometric shoot/session --camera cam3 --json

ΔE2000 in brackets is shown but not judged: a filtered camera is not colourimetric (see
:class:`studio.calibration.result.Thresholds`). Exit code 0 when every asked camera was calibrated, 1 when some failed (their errors are
printed; their previous calibrations are kept), 2 on a usage or input error.
"""

from __future__ import annotations

import json
import sys

from studio.cli import CliError, open_session_arg

COLUMNS = [("heldout_median_de", "ΔE00 med (held out)"), ("heldout_p95_de", "ΔE00 p95"),
           ("heldout_rel_median", "rel. err med"), ("heldout_rel_p95", "rel. err p95"),
           ("tone_rms", "tone RMS"), ("response_uncertainty", "σ/peak"), ("outlier_share", "outliers")]
LEGEND = ("ΔE00 in brackets is shown, not judged: a filtered camera is not colourimetric, its fit is judged "
          "by the relative error.")


def _table(cals: dict, errors: dict[str, str], thresholds) -> str:
    """Plain-text summary: per camera the checks and their verdict (the supervisor's thresholds,
    :func:`studio.calibration.review.camera_checks` — the rule the review panel shows)."""
    from studio.calibration.review import camera_checks

    head = ["camera", "patches"] + [title for _, title in COLUMNS] + ["verdict"]
    lines = []
    for cam, cal in cals.items():
        c = camera_checks(cal, thresholds)
        cells = [cam, str(int(cal.patches.used.sum()))] + [c.text(key) for key, _ in COLUMNS]
        failing = [k for k, b in c.badges.items() if b == c.overall != "pass"]
        lines.append(cells + [c.overall.upper() + "".join(f" {k}" for k in failing)])
    for cam, err in errors.items():
        lines.append([cam] + ["—"] * (len(COLUMNS) + 1) + [f"FAILED: {err}"])
    widths = [max(len(h), *(len(x[i]) for x in lines)) if lines else len(h) for i, h in enumerate(head)]
    out = ["  ".join(h.ljust(w) for h, w in zip(head, widths))]
    out += ["  ".join(x.ljust(w) for x, w in zip(line, widths)) for line in lines]
    return "\n".join(out)


def run_radiometric(args) -> int:
    from studio.calibration import store
    from studio.calibration.errors import CalibrationInputError
    from studio.calibration.pipeline import CalibrationOptions, calibrate_session
    from studio.cli.progress import run_with_progress
    from studio.session import Session, SessionError

    try:
        session = Session.open(open_session_arg(args.session))
        thresholds = store.load_thresholds(session)
    except (SessionError, FileNotFoundError, store.CalibrationStoreError) as exc:
        raise CliError(str(exc)) from None
    options = CalibrationOptions(frames=args.frames, method=args.method, thresholds=thresholds,
                                 **({"charts": tuple(args.chart)} if args.chart else {}))
    try:
        run = run_with_progress(calibrate_session, session, args.camera or None, options,
                                desc="calibrate radiometric", quiet=args.quiet)
    except CalibrationInputError as exc:
        raise CliError(str(exc)) from None
    rows = run.summary_rows()
    if args.json:
        json.dump({"session": str(session.root), "seconds": round(run.seconds, 2), "cameras": rows,
                   "baselines": {c: cal.baselines for c, cal in run.calibrations.items()}},
                  sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        print(_table(run.calibrations, run.errors, thresholds))
        print(LEGEND)
        print(f"{len(run.calibrations)} camera(s) calibrated in {run.seconds:.1f} s; stored in "
              f"{session.root / store.FOLDER}")
    for cam, err in run.errors.items():
        print(f"studio calibrate: {cam}: {err}", file=sys.stderr)
    return 1 if run.errors else 0


def run_review(args) -> int:
    from studio.calibration import store

    from studio.app.review import decision_problem
    from studio.session import Session, SessionError

    if args.accept == args.reject:
        raise CliError("give exactly one of --accept or --reject")
    try:
        session = Session.open(open_session_arg(args.session), check_files=False)
    except SessionError as exc:
        raise CliError(str(exc)) from None
    problem = decision_problem(session, args.camera, args.reviewer)
    if problem:
        raise CliError(problem)
    try:
        cal = store.set_review(session, args.camera, "accepted" if args.accept else "rejected",
                               args.reviewer, args.note)
    except (FileNotFoundError, store.CalibrationStoreError, KeyError) as exc:
        raise CliError(str(exc).strip("'\"")) from None
    print(json.dumps({"camera": cal.camera, **vars(cal.review)}))
    return 0


GEO_HEAD = ["camera", "views used", "rejected", "model", "rms px", "held-out px", "rig rms px", "fx ± σ (px)"]


def _geo_table(run) -> str:
    """Plain-text summary of a geometric calibration: per camera, then per stereo pair."""
    lines = []
    for row in run.summary_rows():
        if row["status"] == "failed":
            lines.append([row["camera"]] + ["—"] * (len(GEO_HEAD) - 2) + [f"FAILED: {row['error']}"])
            continue
        lines.append([row["camera"], str(row["views_used"]), str(row["views_rejected"]), str(row["model"]),
                      f"{row['rms_px']:.3f}", f"{row['heldout_px']:.3f}", f"{row['rig_rms_px']:.3f}",
                      f"{row['fx']:.2f} ± {row['fx_sigma']:.2f}"])
    widths = [max(len(h), *(len(x[i]) for x in lines)) if lines else len(h) for i, h in enumerate(GEO_HEAD)]
    out = ["  ".join(h.ljust(w) for h, w in zip(GEO_HEAD, widths))]
    out += ["  ".join(x.ljust(w) for x, w in zip(line, widths)) for line in lines]
    if run.pairs:
        out.append("")
        out.append("pair          baseline mm   rotation °   board triangulated RMS mm   views")
        for p in run.pair_rows():
            out.append(f"{p['pair']:<13} {p['baseline_mm']:>11.3f}   {p['rotation_deg']:>10.3f}   "
                       f"{p['triangulation_rms_mm']:>25.4f}   {p['views']:>5}")
    return "\n".join(out)


def run_geometric(args) -> int:
    from studio.calibration.errors import CalibrationInputError
    from studio.calibration.geometric.pipeline import GeometricOptions, calibrate_session
    from studio.calibration.geometric.store import FOLDER
    from studio.cli.progress import run_with_progress
    from studio.session import Session, SessionError

    try:
        session = Session.open(open_session_arg(args.session))
    except (SessionError, FileNotFoundError) as exc:
        raise CliError(str(exc)) from None
    options = GeometricOptions(reference=args.reference)
    try:
        run = run_with_progress(calibrate_session, session, args.camera or None, options,
                                desc="calibrate geometric", quiet=args.quiet)
    except CalibrationInputError as exc:
        raise CliError(str(exc)) from None
    if args.json:
        json.dump({"session": str(session.root), "seconds": round(run.seconds, 2),
                   "rig_frame": run.extrinsics.rig_frame if run.extrinsics else None,
                   "cameras": run.summary_rows(), "pairs": run.pair_rows(), "warnings": run.warnings},
                  sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        print(_geo_table(run))
        if run.extrinsics:
            print(f"rig frame: {run.extrinsics.rig_frame}")
        print(f"{len(run.geometries)} camera(s) calibrated in {run.seconds:.1f} s; stored in {session.root / FOLDER}")
    for w in run.warnings:
        print(f"studio calibrate: warning: {w}", file=sys.stderr)
    for cam, err in run.errors.items():
        print(f"studio calibrate: {cam}: {err}", file=sys.stderr)
    return 1 if run.errors else 0


def register(sub) -> None:
    from studio.core.radiometric import METHODS

    p = sub.add_parser("calibrate", help="radiometric and geometric calibration of a session's cameras",
                       description=__doc__.split("\n\n")[0])
    kinds = p.add_subparsers(dest="kind", metavar="KIND")
    r = kinds.add_parser("radiometric", help="tone curves and spectral responses from the chart footage")
    r.add_argument("session", help="session folder (or its session.json)")
    r.add_argument("--camera", action="append", help="camera id (repeat; default: every camera)")
    r.add_argument("--chart", action="append", help="chart to use (repeat; default: every chart filmed)")
    r.add_argument("--frames", type=int, help="chart frames averaged per camera (default: all)")
    r.add_argument("--method", choices=METHODS, default="prior", help="response estimator (default prior)")
    r.add_argument("--json", action="store_true", help="print the summary as JSON")
    r.add_argument("--quiet", action="store_true", help="no progress bar")
    r.set_defaults(func=run_radiometric)
    g = kinds.add_parser("geometric", help="intrinsics, distortion and rig poses from the board footage")
    g.add_argument("session", help="session folder (or its session.json); synchronised (studio sync) first")
    g.add_argument("--camera", action="append", help="camera id to store (repeat; default: every camera)")
    g.add_argument("--reference", help="camera defining the rig frame (default: the rig's first)")
    g.add_argument("--json", action="store_true", help="print K, dist, R, t and the summary as JSON")
    g.add_argument("--quiet", action="store_true", help="no progress bar")
    g.set_defaults(func=run_geometric)
    v = kinds.add_parser("review", help="accept or reject a camera's calibration")
    v.add_argument("session")
    v.add_argument("camera")
    v.add_argument("--accept", action="store_true")
    v.add_argument("--reject", action="store_true")
    v.add_argument("--reviewer", default="", help="who decided")
    v.add_argument("--note", default="", help="why")
    v.set_defaults(func=run_review)
