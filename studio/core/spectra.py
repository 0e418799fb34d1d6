"""The studio's wavelength grid and the resampling of spectral data onto it.

Every spectrum the studio exchanges (reflectance, camera responses, illuminants, filters) lives on
:data:`WAVELENGTHS`: 400-720 nm in 10 nm steps, 33 bands, the bands of the thesis's multispectral
camera (thesis §4.2.1). A value on this grid is the spectrum *averaged over a band* centred on the
wavelength: :func:`band_matrix` models a band as a triangle of 10 nm FWHM, the usual instrument
function of 10 nm-pitch spectrophotometers and narrow-band filter cameras.

Physical models evaluate on the finer :data:`FINE_WAVELENGTHS` (380-740 nm, 5 nm) and are
band-averaged onto the 33 bands; the 5 nm step changes modelled skin reflectance by 2.7e-4 RMS
against a 2 nm grid (measured on 800 fitted Xiao 2016 spectra), a tenth of the fit residual.

Resampling uses colour-science's :class:`colour.SpectralDistribution` (Sprague/cubic
interpolation, constant extrapolation); it refuses data that do not cover the grid unless asked to
extrapolate, because silently extending a camera response is how calibrations go wrong.
"""

from __future__ import annotations

import csv
import io
from pathlib import Path

import numpy as np

__all__ = ["WAVELENGTHS", "N_BANDS", "FINE_WAVELENGTHS", "SpectralGridError", "resample",
           "band_matrix", "check_spectral", "read_spectral_csv", "write_spectral_csv"]

WAVELENGTHS = np.arange(400.0, 721.0, 10.0)  # nm, (33,)
WAVELENGTHS.setflags(write=False)
N_BANDS = WAVELENGTHS.size
BAND_FWHM = 10.0  # nm
FINE_WAVELENGTHS = np.arange(380.0, 741.0, 5.0)  # nm, (73,)
FINE_WAVELENGTHS.setflags(write=False)


class SpectralGridError(ValueError):
    """Spectral data on the wrong grid, with the wrong shape, or not covering 400-720 nm."""


def check_spectral(values, name: str = "spectrum", axis: int = -1) -> np.ndarray:
    """Return ``values`` as a float array whose ``axis`` has the 33 bands, or raise clearly."""
    arr = np.asarray(values, dtype=float)
    if arr.ndim == 0 or arr.shape[axis] != N_BANDS:
        raise SpectralGridError(
            f"{name} must have {N_BANDS} bands (400-720 nm, 10 nm) along axis {axis}; got shape "
            f"{arr.shape}. Resample it with studio.core.spectra.resample(wavelengths, values).")
    return arr


def resample(wavelengths, values, target=WAVELENGTHS, *, extrapolate_nm: float = 0.0,
             interpolator: str = "auto") -> np.ndarray:
    """Resample spectral data onto ``target`` (default: the 33-band grid).

    Parameters
    ----------
    wavelengths : (K,) nm, strictly increasing.
    values : (K,) or (K, C) samples at ``wavelengths`` (C spectra as columns).
    target : (T,) nm.
    extrapolate_nm : how far (nm) the data may be extended beyond its range, by holding the end
        value; 0 (default) requires the data to cover ``target``.
    interpolator : "auto" (colour-science's choice: Sprague for uniform data, cubic spline
        otherwise), or "linear".

    Returns (T,) or (T, C).
    """
    import colour

    wl = np.asarray(wavelengths, dtype=float)
    vals = np.asarray(values, dtype=float)
    if wl.ndim != 1 or wl.size < 2:
        raise SpectralGridError(f"wavelengths must be a 1-D array of ≥ 2 values, got shape {wl.shape}")
    if np.any(np.diff(wl) <= 0):
        raise SpectralGridError("wavelengths must be strictly increasing")
    if vals.shape[0] != wl.size:
        raise SpectralGridError(f"values have {vals.shape[0]} rows for {wl.size} wavelengths")
    if wl.max() < 10:  # a unit mistake, not a spectrum: say which unit is expected
        raise SpectralGridError(f"wavelengths look like micrometres ({wl.min()}-{wl.max()}); give nm")
    if wl.min() < 100 or wl.max() > 3000:
        raise SpectralGridError(f"wavelengths {wl.min()}-{wl.max()} are not in nm of the optical range")
    tgt = np.asarray(target, dtype=float)
    lo_gap, hi_gap = wl[0] - tgt[0], tgt[-1] - wl[-1]
    if max(lo_gap, hi_gap) > extrapolate_nm + 1e-9:
        raise SpectralGridError(
            f"data cover {wl[0]:g}-{wl[-1]:g} nm but {tgt[0]:g}-{tgt[-1]:g} nm is needed "
            f"(pass extrapolate_nm to hold the end values over a gap up to that size)")
    if not np.all(np.isfinite(vals)):
        raise SpectralGridError("spectral values contain NaN or infinity")
    cols = vals.reshape(wl.size, -1)
    out = np.empty((tgt.size, cols.shape[1]))
    inside = (tgt >= wl[0]) & (tgt <= wl[-1])
    for j in range(cols.shape[1]):
        if interpolator == "linear" or wl.size < 6:
            out[:, j] = np.interp(tgt, wl, cols[:, j])
            continue
        sd = colour.SpectralDistribution(dict(zip(wl, cols[:, j])))
        out[inside, j] = sd[tgt[inside]]
        out[tgt < wl[0], j] = cols[0, j]
        out[tgt > wl[-1], j] = cols[-1, j]
    return out.reshape((tgt.size,) + vals.shape[1:])


def band_matrix(source=FINE_WAVELENGTHS, centres=WAVELENGTHS, fwhm: float = BAND_FWHM) -> np.ndarray:
    """Matrix (len(centres), len(source)) averaging a finely sampled spectrum into bands.

    Each band is a triangle of full width at half maximum ``fwhm`` nm centred on its wavelength,
    normalised to unit sum, so a flat spectrum stays flat.
    """
    src = np.asarray(source, dtype=float)
    cen = np.asarray(centres, dtype=float)
    weights = np.maximum(0.0, 1.0 - np.abs(cen[:, None] - src[None, :]) / fwhm)
    sums = weights.sum(axis=1, keepdims=True)
    if np.any(sums == 0):
        raise SpectralGridError("source grid too coarse for the requested bands")
    return weights / sums


def read_spectral_csv(path: str | Path) -> tuple[np.ndarray, dict[str, np.ndarray], list[str]]:
    """Read a resources-style CSV: ``#`` comment lines (source, units), a header, numeric rows.

    The first column must be the wavelength in nm. Returns (wavelengths, {column: values},
    comment lines).
    """
    text = Path(path).read_text(encoding="utf-8")
    comments = [ln[1:].strip() for ln in text.splitlines() if ln.startswith("#")]
    body = "\n".join(ln for ln in text.splitlines() if ln.strip() and not ln.startswith("#"))
    rows = list(csv.reader(io.StringIO(body)))
    if len(rows) < 3:
        raise SpectralGridError(f"{path}: needs a header and at least two rows")
    header = [h.strip() for h in rows[0]]
    if not header[0].lower().startswith("wavelength"):
        raise SpectralGridError(f"{path}: first column must be the wavelength in nm, got {header[0]!r}")
    try:
        data = np.array([[float(x) for x in r] for r in rows[1:]])
    except ValueError as exc:
        raise SpectralGridError(f"{path}: non-numeric value ({exc})") from None
    if data.shape[1] != len(header):
        raise SpectralGridError(f"{path}: rows have {data.shape[1]} columns, header {len(header)}")
    return data[:, 0], {h: data[:, i] for i, h in enumerate(header) if i > 0}, comments


def write_spectral_csv(path: str | Path, wavelengths, columns: dict[str, np.ndarray],
                       comments: list[str] = ()) -> None:
    """Write spectral columns in the format :func:`read_spectral_csv` reads."""
    lines = [f"# {c}" for c in comments]
    lines.append(",".join(["wavelength_nm", *columns]))
    cols = [np.asarray(v, dtype=float) for v in columns.values()]
    for i, w in enumerate(np.asarray(wavelengths, dtype=float)):
        lines.append(",".join([f"{w:g}", *(f"{c[i]:.8g}" for c in cols)]))
    Path(path).write_text("\n".join(lines) + "\n", encoding="utf-8")


def read_spectra_table(path: str | Path, extrapolate_nm: float = 0.0) -> tuple[list[str], np.ndarray]:
    """Read many spectra from a CSV: one spectrum per row, wavelength (nm) column headers.

    Layout: optional ``#`` comment lines; a header row whose numeric entries are wavelengths in
    nm (e.g. ``id,400,410,...,720`` or ``360,370,...,740``); a non-numeric first column is an id.
    Reflectance may be a fraction or percent, the same in every row (:func:`_as_fraction`: a
    file or a row in mixed units is refused, never rescaled as a whole). Returns (ids,
    spectra (N, 33) resampled onto :data:`WAVELENGTHS`). ``extrapolate_nm``: as :func:`resample`.
    """
    lines = [ln for ln in Path(path).read_text(encoding="utf-8-sig").splitlines()
             if ln.strip() and not ln.startswith("#")]
    if len(lines) < 2:
        raise SpectralGridError(f"{path}: needs a header of wavelengths and at least one spectrum")
    rows = list(csv.reader(lines))
    header = [h.strip() for h in rows[0]]
    cols, wl = [], []
    for i, h in enumerate(header):
        try:
            wl.append(float(h.lower().replace("nm", "")))
            cols.append(i)
        except ValueError:
            continue
    if len(wl) < 5:
        raise SpectralGridError(f"{path}: the header must name the wavelengths in nm (found {len(wl)})")
    id_col = 0 if 0 not in cols else None
    ids, values = [], []
    for n, row in enumerate(rows[1:], start=2):
        try:
            values.append([float(row[i]) for i in cols])
        except (ValueError, IndexError):
            raise SpectralGridError(f"{path}, line {n}: expected {len(cols)} numbers") from None
        ids.append(row[id_col] if id_col is not None else str(n - 1))
    arr = np.array(values)
    arr = _as_fraction(arr, [n for n in range(2, len(rows) + 1)], path)
    order = np.argsort(wl)
    return ids, resample(np.array(wl)[order], arr[:, order].T, extrapolate_nm=extrapolate_nm).T


#: above this a reflectance value is read as percent (a fraction is ≤ 1, a little more for
#: gloss or fluorescence; skin in percent is 3-70 over 400-720 nm)
PERCENT_ABOVE = 1.5


def _as_fraction(arr: np.ndarray, lines: list[int], path) -> np.ndarray:
    """(N, B) reflectance rows in one unit → fractions. A row is in percent when its largest value
    exceeds :data:`PERCENT_ABOVE`. Refused (:class:`SpectralGridError`, naming the lines) when
    rows disagree, or a row in percent has most of its values below that (one "45" among
    fractions): dividing the file, or that row, by 100 would fit garbage and call it valid."""
    def show(ns: list[int]) -> str:
        return ", ".join(str(n) for n in ns[:8]) + (f" and {len(ns) - 8} more" if len(ns) > 8 else "")

    percent = np.nanmax(arr, axis=1) > PERCENT_ABOVE
    low_share = np.mean(arr <= PERCENT_ABOVE, axis=1)
    mixed_rows = [n for n, p, share in zip(lines, percent, low_share) if p and share >= 0.5]
    if mixed_rows:
        raise SpectralGridError(
            f"{path}, line {show(mixed_rows)}: mixed units within a row (most values look like fractions, "
            f"some exceed {PERCENT_ABOVE:g} as percent would); give every value of a spectrum in one unit")
    if percent.any() and not percent.all():
        p_lines = [n for n, p in zip(lines, percent) if p]
        f_lines = [n for n, p in zip(lines, percent) if not p]
        raise SpectralGridError(
            f"{path}: mixed units: line {show(p_lines)} look{'s' * (len(p_lines) == 1)} like percent "
            f"(values above {PERCENT_ABOVE:g}), line {show(f_lines)} like fractions; give every row in one unit")
    return arr / 100.0 if percent.any() else arr
