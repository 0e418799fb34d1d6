"""``studio skin fit``: reflectance spectra (CSV, one per row) → skin-model parameters (CSV)."""

from __future__ import annotations

import csv
import json
import sys
from pathlib import Path

from studio.cli import CliError


def register(sub) -> None:
    p = sub.add_parser("skin", help="skin model tools: fit measured spectra")
    s = p.add_subparsers(dest="skin_command", metavar="ACTION", required=True)
    f = s.add_parser("fit", help="fit the two-layer skin model to reflectance spectra",
                     description="Input CSV: one spectrum per row, header of wavelengths in nm (any "
                                 "range covering 400-720 nm), optional id first column; fraction or %.")
    f.add_argument("spectra", type=Path, help="CSV of spectra")
    f.add_argument("--out", type=Path, required=True, help="CSV of fitted parameters")
    f.add_argument("--extrapolate-nm", type=float, default=0.0, metavar="NM",
                   help="hold each spectrum's end values up to NM nm beyond its range (e.g. 20 for "
                        "400-700 nm data on the studio's 400-720 nm grid; default 0: refuse)")
    f.add_argument("--fixed", action="append", default=[], metavar="NAME=VALUE",
                   help="hold a parameter (e.g. oxygenation=0.75); may repeat")
    f.set_defaults(func=run_fit)


def run_fit(args) -> int:
    from studio.cli.progress import run_with_progress
    from studio.core.skin import PARAM_NAMES, default_model, fit_reflectance
    from studio.core.spectra import SpectralGridError, read_spectra_table

    if not args.spectra.is_file():
        raise CliError(f"spectra file not found: {args.spectra}")
    try:
        ids, spectra = read_spectra_table(args.spectra, extrapolate_nm=args.extrapolate_nm)
    except (SpectralGridError, UnicodeDecodeError) as exc:
        message = str(exc).replace("extrapolate_nm", "--extrapolate-nm")
        raise CliError(message) from None
    fixed = {}
    for item in args.fixed:
        name, _, value = item.partition("=")
        if name not in PARAM_NAMES:
            raise CliError(f"--fixed {item!r}: unknown parameter (known: {', '.join(PARAM_NAMES)})")
        try:
            fixed[name] = float(value)
        except ValueError:
            raise CliError(f"--fixed {item!r}: value must be a number") from None
    free = tuple(n for n in PARAM_NAMES if default_model().parameters[n].free and n not in fixed)
    fit = run_with_progress(lambda ctx: fit_reflectance(spectra, free=free, fixed=fixed, progress=ctx.progress),
                            desc="skin fit")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    tmp = args.out.with_name(args.out.name + ".tmp")
    with open(tmp, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["id", *PARAM_NAMES, "rmse", "at_bound", "valid"])
        for i, ident in enumerate(ids):
            w.writerow([ident, *(f"{fit.params[n][i]:.6g}" for n in PARAM_NAMES), f"{fit.rmse[i]:.6g}",
                        int(fit.at_bound[i]), int(fit.valid[i])])
    tmp.replace(args.out)
    summary = fit.summary()
    summary.update(out=str(args.out), notes=fit.notes)
    json.dump(summary, sys.stdout, indent=1)
    print()
    share = float(summary.get("fraction_at_bound", 0.0) or 0.0)
    if share > 0.05:
        print(f"studio skin fit: warning: {share:.0%} of the fits ended at a parameter bound: the spectra "
              "may not be skin reflectance, or be in other units (percent vs fraction), or the fixed "
              "parameters may not suit them; their parameters are not estimates", file=sys.stderr)
    return 0
