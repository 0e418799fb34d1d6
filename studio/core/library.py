"""Spectral library: measured camera sensitivities, light sources and colour filters on 33 bands.

* Cameras: the measured RGB sensitivities colour-science ships
  (:data:`colour.MSDS_CAMERA_SENSITIVITIES`: "Nikon 5100 (NPL)", "Sigma SDMerill (NPL)", measured
  by the UK National Physical Laboratory, 380-780 nm, 5 nm). Returned as (33, 3), each channel
  scaled to a peak of 1 (only relative sensitivity matters under the white-balanced convention).
* Light: CIE illuminants and light sources from colour-science (:data:`colour.SDS_ILLUMINANTS`,
  e.g. "LED-B3", a phosphor-converted white LED of CIE 015:2018, Table 7; "D65"), as (33,)
  scaled to 1 at 560 nm.
* Filters: CSV transmittance curves in ``resources/filters`` (idealised long/short/band-pass and
  notch; see ``resources/filters/generate.py``), or any user CSV with a wavelength column in nm
  and a transmittance column (fraction 0-1, or percent if the values exceed 1.5).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from studio.core.spectra import WAVELENGTHS, SpectralGridError, read_spectral_csv, resample
from studio.resources import resources_dir

__all__ = ["camera_names", "camera_response", "illuminant_names", "illuminant", "filter_names",
           "load_filter", "DEFAULT_CAMERA", "DEFAULT_ILLUMINANT", "DEFAULT_FILTER"]

DEFAULT_CAMERA = "Nikon 5100 (NPL)"
DEFAULT_ILLUMINANT = "LED-B3"
# First of `studio filters rank` on real skin (Xiao 2016 spectra) for the default camera and light;
# second by the six-mode bound alone (long-pass 475 nm is first there but tracks blood worse).
DEFAULT_FILTER = "bandpass-500-600"


def camera_names() -> list[str]:
    import colour

    return sorted(colour.MSDS_CAMERA_SENSITIVITIES.keys())


def camera_response(name: str = DEFAULT_CAMERA) -> np.ndarray:
    """Measured RGB spectral sensitivity (33, 3), each channel normalised to a peak of 1."""
    import colour

    try:
        msds = colour.MSDS_CAMERA_SENSITIVITIES[name]
    except KeyError:
        raise KeyError(f"unknown camera {name!r}; known: {camera_names()}") from None
    # Sigma's data stop at 680 nm where its response is already < 1 % of peak (IR-cut filter):
    # holding the end value up to 720 nm is then harmless; a larger gap is refused.
    resp = resample(msds.wavelengths, msds.values, extrapolate_nm=50.0)
    resp = np.clip(resp, 0.0, None)
    return resp / resp.max(axis=0, keepdims=True)


def illuminant_names() -> list[str]:
    import colour

    return sorted(set(colour.SDS_ILLUMINANTS) | set(colour.SDS_LIGHT_SOURCES))


def illuminant(name: str = DEFAULT_ILLUMINANT) -> np.ndarray:
    """Relative spectral power distribution (33,), 1 at 560 nm."""
    import colour

    sd = colour.SDS_ILLUMINANTS.get(name) or colour.SDS_LIGHT_SOURCES.get(name)
    if sd is None:
        raise KeyError(f"unknown illuminant {name!r}; e.g. LED-B1..LED-B5, D65, A")
    spd = resample(sd.wavelengths, sd.values)
    ref = spd[list(WAVELENGTHS).index(560.0)]
    if ref <= 0:
        raise SpectralGridError(f"illuminant {name!r} has no power at 560 nm")
    return spd / ref


def _filters_dir() -> Path:
    return resources_dir() / "filters"


def filter_names() -> list[str]:
    """Names of the built-in filters (CSV files in ``resources/filters``)."""
    return sorted(p.stem for p in _filters_dir().glob("*.csv"))


def load_filter(name_or_path: str | Path) -> tuple[str, np.ndarray]:
    """A filter's (name, transmittance (33,) in [0, 1]) from a built-in name or a CSV path."""
    path = Path(name_or_path)
    if not path.suffix:
        path = _filters_dir() / f"{name_or_path}.csv"
        if not path.exists():
            raise KeyError(f"unknown filter {name_or_path!r}; built-in: {', '.join(filter_names())}")
    if not path.exists():
        raise FileNotFoundError(f"filter file not found: {path}")
    wl, cols, _ = read_spectral_csv(path)
    if not cols:
        raise SpectralGridError(f"{path}: needs a transmittance column after the wavelengths")
    values = next(iter(cols.values()))
    if values.max() > 1.5:  # given in percent
        values = values / 100.0
    if values.min() < -1e-6 or values.max() > 1.0 + 1e-6:
        raise SpectralGridError(f"{path}: transmittance must be within 0-1 (or 0-100 %)")
    return path.stem, np.clip(resample(wl, values, interpolator="linear"), 0.0, 1.0)
