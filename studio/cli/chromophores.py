"""``studio chromophores``: a texture pair and its camera-pair model → hemoglobin, melanin,
specular, diffuse, residual and uncertainty maps on disk (EXR and/or 16-bit PNG)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from studio.cli import CliError
from studio.cli._models import add_model_options, model_from_args

EPILOG = """examples:
  studio chromophores clear.exr filtered.exr --out maps/
  studio chromophores clear.png filtered.png --mode temporal --reference ref_clear.png ref_filtered.png --out maps/
  studio chromophores --sample --out maps/          (the built-in virtual face)
"""


def register(sub) -> None:
    p = sub.add_parser("chromophores", help="texture pair → hemoglobin/melanin/specular maps",
                       description=__doc__, epilog=EPILOG,
                       formatter_class=__import__("argparse").RawDescriptionHelpFormatter)
    p.add_argument("clear", nargs="?", help="clear camera texture (EXR, 16-bit PNG/TIFF; linear RGB)")
    p.add_argument("filtered", nargs="?", help="filtered camera texture, same UV layout")
    p.add_argument("--sample", action="store_true", help="use the built-in sample texture pair")
    p.add_argument("--out", required=True, type=Path, help="folder for the maps")
    p.add_argument("--mode", choices=["six", "three", "temporal", "delta"], default="six",  # studio.app.inspector.MODES
                   help="six (default), three (RGB, no specular), temporal (melanin from the "
                        "reference), delta (temporal maps + Δ-hemoglobin against the reference)")
    p.add_argument("--reference", nargs=2, metavar=("CLEAR", "FILTERED"),
                   help="reference frame's texture pair (temporal and delta modes)")
    p.add_argument("--noise", type=float, default=None,
                   help="per-channel pixel noise σ, linear units (default 0.0015)")
    p.add_argument("--roi", nargs=4, type=int, metavar=("X0", "Y0", "X1", "Y1"),
                   help="also report this region (texel columns X0..X1-1, rows Y0..Y1-1) by the joint "
                        "ROI estimator: one hemoglobin and melanin for the region, ±1σ (JSON key 'roi')")
    p.add_argument("--format", default="exr,png", help="comma list of exr, png (default both)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    add_model_options(p)
    p.set_defaults(func=run)


def run(args) -> int:
    from studio.app.inspector import invert_mode, mode as get_mode, saturation_limit
    from studio.cli.progress import run_with_progress
    from studio.core.chromophores import DEFAULT_NOISE
    from studio.core.images import ImageError, check_map_folder, read_texture_pair
    from studio.engine import chromophore_steps as steps

    formats = tuple(f.strip() for f in args.format.split(",") if f.strip())
    if not set(formats) <= {"exr", "png"}:
        raise CliError(f"--format takes exr and/or png, got {args.format!r}")
    try:   # before the inversion: a bad --out must not cost the whole run
        check_map_folder(args.out)
    except ImageError as exc:
        raise CliError(f"--out {exc}") from None
    noise = DEFAULT_NOISE if args.noise is None else args.noise
    if args.sample:
        if args.clear or args.filtered:
            raise CliError("give texture files or --sample, not both")
        if args.model or args.camera or args.filter_name or args.illuminant or args.reference:
            raise CliError("--sample brings its own camera pair and reference frame; drop "
                           "--model/--camera/--filter/--illuminant/--reference")
        from studio.synth.sample_texture import make_sample

        sample = make_sample()
        model = sample.model
        frame, reference, sat = sample.frames["flushed"], sample.frames["neutral"], 1.0
    else:
        if not (args.clear and args.filtered):
            raise CliError("give the clear and the filtered texture (or --sample)")
        model = model_from_args(args)
        try:
            frame, sat = read_texture_pair(args.clear, args.filtered)
            reference = None
            if args.reference:
                reference, sat_r = read_texture_pair(*args.reference)
                sat = min(sat, sat_r)
        except ImageError as exc:
            raise CliError(str(exc)) from None
    saturation = saturation_limit(sat)
    mode = args.mode
    if get_mode(mode).needs_reference and reference is None:
        raise CliError(f"--mode {mode} needs --reference CLEAR FILTERED")
    try:
        result = run_with_progress(invert_mode, frame, model, mode, reference, noise, saturation,
                                   desc=f"{mode} inversion", quiet=args.quiet)
    except ValueError as exc:
        raise CliError(str(exc)) from None
    prov = {"inputs": "built-in sample" if args.sample else [str(args.clear), str(args.filtered)],
            "reference": [str(p) for p in args.reference] if args.reference else None,
            "model": model.to_dict()}
    paths = run_with_progress(steps.export_maps, result, args.out, formats, prov, desc="writing maps",
                              quiet=True)
    summary = dict(result.summary)
    summary["written"] = [str(p) for p in paths]
    if args.roi:
        summary["roi"] = _roi_summary(args.roi, frame, model, mode, reference, noise, saturation)
    json.dump(summary, sys.stdout, indent=1)
    print()
    return 0


def _roi_summary(box, frame, model, mode, reference, noise, saturation) -> dict:
    """The joint ROI estimate of ``box`` (x0, y0, x1, y1) as JSON-ready values, and its text."""
    from studio.app.inspector import format_roi_estimate, roi_estimate

    x0, y0, x1, y1 = box
    h, w = frame.shape[:2]
    if not (0 <= x0 < x1 <= w and 0 <= y0 < y1 <= h):
        raise CliError(f"--roi {x0} {y0} {x1} {y1} is not inside the {w}×{h} texture "
                       "(give X0 < X1 ≤ width, Y0 < Y1 ≤ height)")
    try:
        est = roi_estimate(frame, model, mode, slice(y0, y1), slice(x0, x1), reference, noise, saturation)
    except ValueError as exc:
        raise CliError(f"--roi: {exc}") from None
    out = {k: (list(v) if isinstance(v, tuple) else v) for k, v in est.items()}
    out["box"] = [x0, y0, x1, y1]
    out["text"] = format_roi_estimate(est)
    return out
