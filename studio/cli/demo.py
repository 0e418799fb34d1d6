"""``studio demo``: the studio on built-in synthetic data — no hardware, no downloads.

Makes (or reuses) a demo session with the virtual rig (``studio synth --preset demo``) in the
demo folder, then opens the studio on it; ``--headless`` does the same without a window and
prints where everything is. Later stages extend what the demo shows.

The demo folder is ``$STUDIO_DEMO_DIR``, else ``$XDG_DATA_HOME/six-primary-studio/demo``
(``~/.local/share/...``); ``--dir`` overrides both.
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

from studio.cli import CliError


def demo_dir(explicit: str | None = None) -> Path:
    if explicit:
        return Path(explicit).expanduser()
    env = os.environ.get("STUDIO_DEMO_DIR")
    if env:
        return Path(env).expanduser()
    base = os.environ.get("XDG_DATA_HOME") or os.path.join(os.path.expanduser("~"), ".local", "share")
    return Path(base) / "six-primary-studio" / "demo"


def reusable(folder: Path, preset: str, seed: int, frames: int | None) -> tuple[bool, str]:
    """Whether ``folder`` holds a complete, valid demo session made with these settings."""
    from studio import __version__
    from studio.session import Session, SessionError
    from studio.synth.truth import GroundTruth

    if not (folder / "session" / "session.json").exists():
        return False, "no demo session yet"
    try:
        s = Session.open(folder / "session")
        GroundTruth(folder / "truth")
    except SessionError as exc:
        more = f" and {len(exc.problems) - 1} more" if len(exc.problems) > 1 else ""
        return False, f"the existing demo session is not usable ({exc.problems[0]}{more})"
    except (FileNotFoundError, ValueError) as exc:
        return False, f"the existing demo session is not usable ({str(exc).splitlines()[0]})"
    src = s.manifest.source
    want = {"preset": preset, "seed": seed, "generator": f"studio synth {__version__}"}
    got = {k: src.get(k) for k in want}
    if got != want:
        return False, f"the existing demo session was made with {got}, not {want}"
    from studio.synth.presets import PRESETS

    # sessions from before the dark-ended take sequence (no sync marks) lack this field
    flashes = frames if frames is not None else PRESETS[preset].frames if preset in PRESETS else None
    if src.get("flashes_per_take") is None or src.get("flashes_per_take") != flashes:
        return False, f"the existing demo session does not have {flashes} flashes per take"
    return True, "reusing the existing demo session"


def run_demo(args) -> int:
    from studio.cli.progress import run_with_progress
    from studio.synth.synthesize import synthesize

    folder = demo_dir(args.dir)
    ok, why = (False, "--fresh given") if args.fresh else reusable(folder, args.preset, args.seed, args.frames)
    print(f"studio demo: {why} ({folder})", file=sys.stderr)
    made = None
    if not ok:
        try:
            made = run_with_progress(synthesize, folder, args.preset, seed=args.seed, frames=args.frames,
                                     force=True, desc=f"demo session ({args.preset})", quiet=args.quiet)
        except (ValueError, OSError) as exc:
            raise CliError(str(exc)) from None
    session = folder / "session"
    summary = _summary(folder, made)
    summary["pipeline"] = _run_pipeline(session, args.quiet)
    summary["calibration"] = _calibrate(session, args.quiet)
    summary["reconstruction"] = _reconstruct(session, args.mesh_flashes, args.quiet)
    if args.headless:
        if args.json:
            json.dump(summary, sys.stdout, indent=2)
            sys.stdout.write("\n")
        else:
            print(f"demo session: {summary['session']}\nground truth: {summary['truth']}\n"
                  f"takes: {', '.join(summary['takes'])} ({summary['cameras']} cameras, "
                  f"{summary['resolution']})")
            print(f"radiometric calibration ({session / 'calibration' / 'radiometric'}):")
            print(summary["calibration"]["table"])
            print(f"\nsteps (studio status {session}):")
            print(summary["pipeline"]["table"])
            rec = summary["reconstruction"]
            print(f"\nreconstruction: {rec['text']}")
            print(_next_steps(session, summary))
        return 0
    from studio.cli.gui import open_gui

    return open_gui(lambda window: open_in_window(window, session))


def _next_steps(session: Path, summary: dict) -> str:
    """What the table means and what to run next, for someone without a display."""
    from studio.cli.calibrate import LEGEND

    cal = summary["calibration"]
    lines = [LEGEND]
    failing = [r["camera"] for r in cal.get("cameras", []) if r.get("status") == "failed"] + list(cal.get("errors", {}))
    if failing:
        lines.append(f"FAILED cameras ({', '.join(sorted(set(failing)))}): their chart footage could not be measured "
                     "(the reason is printed above); their earlier calibration, if any, is kept.")
    lines.append("A verdict is PASS/WARN/FAIL against the supervisor's thresholds; "
                 "FAIL names the check that failed (review it in the GUI's calibration panel).")
    lines += ["", "Produced:",
              f"  the capture session    {session}   (videos of every camera, rig log, calibration captures)",
              f"  its ground truth       {summary['truth']}",
              f"  radiometric calibration {session / 'calibration' / 'radiometric'}   (one JSON per camera)",
              f"  synchronisation        {session / 'sync'}   (one JSON per recording)",
              f"  geometric calibration  {session / 'calibration' / 'geometric'}   (one JSON per camera: K, dist, R, t in mm)",
              f"  meshes                 {session / 'reconstruction'}   (PLY per flash, rig frame, mm)",
              "Next:",
              f"  studio run {session}                     # every remaining step (all flashes of all takes: long)",
              f"  studio calibrate review {session} cam1 --accept --reviewer NAME      # a supervisor's decision",
              "  studio chromophores --sample --mode delta --out maps/               # hemoglobin maps, built-in face",
              f"  studio demo                                                          # the studio on this session (needs a display)"]
    return "\n".join(lines)


def open_in_window(window, session: Path) -> None:
    """Hook for the GUI: hand the session to the window (``open_session`` when the window has
    it — later issues add it), else show its path in the status bar."""
    window.demo_session = session
    opener = getattr(window, "open_session", None)
    if callable(opener):
        opener(session)
    else:
        window.statusBar().showMessage(f"Demo session: {session}")
    window.setWindowTitle(f"{window.windowTitle()} — demo")


def _run_pipeline(session: Path, quiet: bool) -> dict:
    """`studio run --until "calibrate geometric"` on the demo session: radiometric calibration,
    sync of every recording, geometric calibration — each done once and reused while unchanged."""
    from studio.app import pipeline, pipeline_steps  # noqa: F401 (registers the steps)
    from studio.cli.progress import run_with_progress
    from studio.cli.run import _json_rows, _table

    report = run_with_progress(pipeline.run, session, until="calibrate geometric", desc="demo: steps", quiet=quiet)
    return {"steps": _json_rows(report.final), "table": _table(report.final),
            "failed": {f"{s} {j}": e for (s, j), e in report.failed.items()}}


def _reconstruct(session: Path, flashes: int, quiet: bool) -> dict:
    """Meshes of the first ``flashes`` flashes of the first take (the whole take is `studio run`'s)."""
    from studio.calibration.geometric import load_rig_geometry
    from studio.cli.progress import run_with_progress
    from studio.reconstruct.steps import reconstruct_session
    from studio.session import Session

    s = Session.open(session, check_files=False)
    if flashes <= 0 or not s.manifest.takes:
        return {"flashes": [], "text": "not asked for"}
    try:
        load_rig_geometry(s)
    except (FileNotFoundError, ValueError) as exc:
        return {"flashes": [], "text": f"skipped: {str(exc).splitlines()[0]}"}
    take = s.manifest.takes[0].name
    try:
        out = run_with_progress(reconstruct_session, s, take, list(range(flashes)), desc=f"demo: meshes of {take}",
                                quiet=quiet)
    except (FileNotFoundError, ValueError) as exc:
        return {"flashes": [], "text": f"skipped: {str(exc).splitlines()[0]}"}
    rows = [{k: e.get(k) for k in ("flash", "triangles", "agreement_mm", "problems")} for e in out["flashes"]]
    text = "; ".join(f"{take} flash {r['flash']}: " + (f"{r['triangles']:,} triangles" if r["triangles"] else
                                                        f"no mesh ({(r['problems'] or ['?'])[-1]})")
                     for r in rows) or "no flash"
    return {"take": take, "flashes": rows, "text": text}


def _calibrate(session: Path, quiet: bool) -> dict:
    """Radiometric calibration of the demo session's cameras, once (reused while stored); a
    session without chart footage (``--no-calibration`` shoots) is reported, not an error."""
    from studio.calibration import store
    from studio.calibration.errors import CalibrationInputError
    from studio.calibration.pipeline import calibrate_session
    from studio.cli.calibrate import _table
    from studio.cli.progress import run_with_progress
    from studio.session import Session

    try:
        cals = store.load_calibrations(session)
    except store.CalibrationStoreError:
        cals = {}
    if len(cals) < len(Session.open(session).manifest.rig.cameras):
        try:
            run = run_with_progress(calibrate_session, session, desc="demo: radiometric calibration", quiet=quiet)
        except CalibrationInputError as exc:
            return {"cameras": [], "errors": {}, "table": f"skipped: {exc}"}
        rows, errors, cals = run.summary_rows(), run.errors, run.calibrations
    else:
        rows = [{"camera": c, "status": "calibrated", "patches": int(cal.patches.used.sum()),
                 **{k: round(float(v), 4) for k, v in cal.stats.items()}} for c, cal in cals.items()]
        errors = {}
    return {"cameras": rows, "errors": errors, "table": _table(cals, errors, store.load_thresholds(session))}


def _summary(folder: Path, made) -> dict:
    from studio.session import Session

    s = Session.open(folder / "session")
    cams = s.manifest.rig.cameras
    out = {"session": str(folder / "session"), "truth": str(folder / "truth"),
           "takes": [t.name for t in s.manifest.takes], "cameras": len(cams),
           "resolution": f"{cams[0].resolution[0]}×{cams[0].resolution[1]}",
           "made_now": made is not None}
    if made is not None:
        out["seconds"] = round(made.seconds, 1)
    return out


def register(sub) -> None:
    from studio.synth.presets import PRESETS

    p = sub.add_parser("demo", help="open the studio on a built-in synthetic demo session",
                       description=__doc__.split("\n\n")[0])
    p.add_argument("--headless", action="store_true", help="no window: make/reuse the session and print where it is")
    p.add_argument("--dir", help="demo folder (default $STUDIO_DEMO_DIR or ~/.local/share/six-primary-studio/demo)")
    p.add_argument("--preset", choices=sorted(PRESETS), default="demo", help="virtual shoot preset (default demo)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--frames", type=int, help="frames per take (default: the preset's)")
    p.add_argument("--fresh", action="store_true", help="re-render the demo session even if one exists")
    p.add_argument("--mesh-flashes", type=int, default=3, metavar="N",
                   help="reconstruct the first N flashes of the first take (default 3; 0: none)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--json", action="store_true", help="with --headless: print the summary as JSON")
    p.set_defaults(func=run_demo)
