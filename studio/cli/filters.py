"""``studio filters rank``: which filter to put on the second camera of each pair."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from studio.cli import CliError


def register(sub) -> None:
    p = sub.add_parser("filters", help="filter advisor: rank colour filters for the filtered cameras")
    s = p.add_subparsers(dest="filters_command", metavar="ACTION", required=True)
    r = s.add_parser("rank", help="rank built-in and user filters by the expected hemoglobin error")
    r.add_argument("--camera", help="camera of the library (default Nikon 5100 (NPL))")
    r.add_argument("--response", type=Path, help="CSV of a measured RGB response (wavelength, R, G, B)")
    r.add_argument("--illuminant", help="light (default LED-B3)")
    r.add_argument("--filter", dest="filters", action="append", default=[], type=Path,
                   metavar="CSV", help="a user filter curve (wavelength_nm, transmittance); may repeat")
    r.add_argument("--only-user", action="store_true", help="rank only the --filter curves")
    r.add_argument("--skin", type=Path, help="CSV of real skin spectra: rank by the blood-change "
                                              "error measured on them (slower), not only the bound")
    r.add_argument("--noise", type=float, default=0.005, help="relative pixel noise (default 0.005)")
    r.add_argument("--json", action="store_true", help="print JSON instead of a table")
    r.set_defaults(func=run_rank)


def run_rank(args) -> int:
    import numpy as np

    from studio.cli.progress import run_with_progress
    from studio.core import library as lib
    from studio.core.filter_advisor import rank_filters
    from studio.core.spectra import SpectralGridError, read_spectra_table, read_spectral_csv, resample

    try:
        if args.response:
            wl, cols, _ = read_spectral_csv(args.response)
            if len(cols) < 3:
                raise CliError(f"{args.response}: needs R, G, B columns")
            clear = np.clip(resample(wl, np.stack(list(cols.values())[:3], axis=1)), 0, None)
        else:
            clear = lib.camera_response(args.camera or lib.DEFAULT_CAMERA)
        light = lib.illuminant(args.illuminant or lib.DEFAULT_ILLUMINANT)
        filters = {} if args.only_user else {n: lib.load_filter(n)[1] for n in lib.filter_names()}
        for path in args.filters:
            name, t = lib.load_filter(path)
            filters[name] = t
        spectra = read_spectra_table(args.skin)[1] if args.skin else None
    except (KeyError, FileNotFoundError, SpectralGridError) as exc:
        raise CliError(str(exc).strip("'\"")) from None
    if not filters:
        raise CliError("no filters to rank (give --filter CSV)")
    scores, reference = run_with_progress(
        lambda ctx: rank_filters(clear, light, filters, spectra=spectra, noise=args.noise, progress=ctx.progress),
        desc="ranking filters", quiet=args.json)
    if args.json:
        json.dump({"filters": [s.as_dict() for s in scores], "reference": reference}, sys.stdout, indent=1)
        print()
        return 0
    key = "change error (real skin)" if spectra is not None else ""
    print(f"{'rank':>4}  {'filter':<20} {'σ(Ch)/Ch six':>13} {'temporal':>9} {'light':>6} {'ROI 25':>7}  {key}")
    for s in scores:
        extra = f"{s.change_error:.3f}" if s.change_error is not None else ""
        flag = "  too dark for stereo" if s.too_dark else ""
        print(f"{s.rank:>4}  {s.name:<20} {s.hb_error_six:>13.3f} {s.hb_error_temporal:>9.3f} "
              f"{s.transmittance:>6.2f} {s.roi_error_25:>7.3f}  {extra}{flag}")
    print(f"\nreference: RGB only with no specular {reference['three_rgb_no_specular']:.3f}; "
          f"six channels without a filter: {reference['six_without_filter']} (specular not separable)")
    print(f"noise {args.noise:.1%} of the pixel value per channel; 'light' = filtered-camera throughput; "
          "'ROI 25' = predicted median error of a +50 % blood change on a 25-texel ROI (joint estimate: "
          "bound + model-mismatch floor; the floor varies by filter — measure with --skin)")
    return 0
