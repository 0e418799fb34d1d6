"""The multispectral capture: bracketed band images → HDR → each patch's spectral radiance, and
the light's spectrum from patches of known reflectance (thesis §4.2.1).

A monochrome camera behind a liquid-crystal tunable filter images the chart in 33 bands
(400–720 nm) at several exposures each (manifest ``calibration.multispectral[*]``: 12-bit DN in
16-bit PNG, stored as DN · 2^(16 − bit depth)), with the device's factory per-band sensitivity
as a ``studio.multispectral-calibration/1`` JSON.

**HDR merge** (Robertson, Borman & Stevenson 1999, "Dynamic range improvement through multiple
exposures", ICIP, vol. 3, pp. 159–163). With a known response f, the maximum-likelihood
irradiance of a pixel from exposures t_e and values z_e is

    x = Σ_e w(z_e) · t_e · f⁻¹(z_e) / Σ_e w(z_e) · t_e²

(their eq. 8, the M-step with the response fixed). This camera is linear (dark-subtracted
12-bit DN), so f⁻¹(z) = z and x is in DN per ms. w is Robertson's certainty weight, a Gaussian
bump over the range, exp(−4 (z − c)² / c²) with c half of full scale, set to zero at and above
:data:`SATURATION_FRACTION` of full scale (clipped: no information about x) and at zero (clipped
below). The t² in the denominator makes long exposures — with more photons — count more, as they
should. OpenCV's ``cv2.createMergeRobertson`` is not used: it takes 8-bit images only (its
response is a 256-entry table; 16-bit input fails in ``cv2.LUT``), and would re-estimate a
response this camera does not need.

**Radiance** = x / (counts_per_unit · s(λ_b)) with s the factory sensitivity: relative spectral
radiance (the unit of the multispectral model, :mod:`studio.synth.multispectral`: scene
radiance × exposure-independent constants), comparable across bands.

**The light**: a patch of reflectance ρ(λ) under light L(λ) returns radiance ∝ ρ(λ)·L(λ)·k_p
(k_p its irradiance geometry: a scalar per patch), so L ∝ radiance_p / ρ_p for every patch of
known reflectance; the near-neutral, light patches (the white and the greys, where ρ is large
and flat and the ratio least noisy) are combined, each normalised, by their median.
"""

from __future__ import annotations

import json
from collections import defaultdict
from dataclasses import dataclass, field

import cv2
import numpy as np

from studio.calibration.detection import ChartDetection, detect_chart, detection_from_corners
from studio.calibration.errors import CalibrationInputError, MultispectralDataError
from studio.calibration.sampling import sample_patches
from studio.core.spectra import WAVELENGTHS
from studio.engine.progress import Progress, as_progress
from studio.session import Session
from studio.core.charts import Chart, chart as get_chart

__all__ = ["MultispectralCube", "PatchRadiance", "load_cube", "merge_robertson", "robertson_weight",
           "detection_image", "patch_radiance", "neutral_patches", "light_spectrum", "measure_multispectral",
           "SATURATION_FRACTION", "DARK_DN"]

#: DN at or above this fraction of full scale are taken as clipped (weight 0)
SATURATION_FRACTION = 0.98
#: a patch whose longest exposure averages fewer DN than this in a band is "dark" there
#: (≈ 6× the read noise of the LCTF camera: the band's value is mostly noise)
DARK_DN = 16.0
#: the ref patches for the light: mean reflectance ≥ this, and relative spectral spread ≤ the next
NEUTRAL_MIN_REFLECTANCE = 0.15
NEUTRAL_MAX_CHROMA = 0.08


@dataclass
class MultispectralCube:
    """The multispectral capture of one chart, merged.

    ``hdr``: (33, H, W) float32 DN per ms (Robertson estimate). ``radiance``: (33, H, W) float32
    relative spectral radiance (``hdr`` / (counts_per_unit · sensitivity)). ``saturated``:
    (33, H, W) bool — clipped at every exposure. ``dn_longest``: (33, H, W) float32 DN of the
    longest exposure. ``exposures_ms``: (33, E). ``sensitivity``: (33,). ``wavelengths``: (33,) nm.
    """

    chart: str
    hdr: np.ndarray
    radiance: np.ndarray
    saturated: np.ndarray
    dn_longest: np.ndarray
    exposures_ms: np.ndarray
    sensitivity: np.ndarray
    wavelengths: np.ndarray
    camera: str = "multispectral"

    @property
    def image_size(self) -> tuple[int, int]:
        return int(self.hdr.shape[2]), int(self.hdr.shape[1])


@dataclass
class PatchRadiance:
    """Each patch's spectral radiance from the multispectral capture.

    ``radiance``, ``std``: (P, 33) relative spectral radiance (trimmed mean and spread of the
    pixels in each patch, per band). ``band_flags``: (P, 33) "ok" | "saturated" | "dark" |
    "outside". ``flags``: (P,) the patch's flag — "ok" only if every band is ok, else the
    first problem met in the order outside, saturated, dark. ``light``: (33,) the light's
    relative spectrum, 1 at 560 nm. ``light_patches``: indices of the patches it came from.
    ``detection``: where the chart was in the multispectral image. ``wavelengths``: (33,) nm.
    """

    chart: str
    radiance: np.ndarray
    std: np.ndarray
    band_flags: np.ndarray
    flags: list[str]
    light: np.ndarray
    light_patches: list[int]
    detection: ChartDetection
    wavelengths: np.ndarray = field(default_factory=lambda: WAVELENGTHS.copy())

    @property
    def ok(self) -> np.ndarray:
        return np.array([f == "ok" for f in self.flags])


def robertson_weight(dn: np.ndarray, full_scale: float) -> np.ndarray:
    """Certainty weight of DN values (Robertson et al. 1999): a bump over the range, 0 when clipped."""
    z = np.asarray(dn, dtype=np.float32)
    c = full_scale / 2.0
    w = np.exp(-4.0 * (z - c) ** 2 / (c * c))
    return np.where((z >= SATURATION_FRACTION * full_scale) | (z <= 0), 0.0, w).astype(np.float32)


def merge_robertson(dn: np.ndarray, exposures_ms: np.ndarray, full_scale: float) -> tuple[np.ndarray, np.ndarray]:
    """Merge (E, H, W) linear DN at exposures (E,) ms into (H, W) DN per ms, and a clipped mask.

    Pixels with no usable exposure (every one clipped) get the shortest exposure's value as a
    lower bound and ``True`` in the mask (returned second, (H, W) bool).
    """
    z = np.asarray(dn, dtype=np.float32)
    t = np.asarray(exposures_ms, dtype=np.float32).reshape(-1, 1, 1)
    if z.ndim != 3 or t.shape[0] != z.shape[0]:
        raise ValueError(f"dn is (E, H, W) with E exposures; got {z.shape} and {t.shape[0]} exposures")
    w = robertson_weight(z, full_scale)
    num = (w * t * z).sum(axis=0)
    den = (w * t * t).sum(axis=0)
    clipped = den <= 0
    shortest = int(np.argmin(t[:, 0, 0]))
    x = np.where(clipped, z[shortest] / t[shortest], num / np.where(clipped, 1.0, den))
    return x.astype(np.float32), clipped


def _read_png(path, full_scale_bits: int) -> np.ndarray:
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise MultispectralDataError(f"multispectral image {path} is missing or not a readable PNG: "
                                     "re-export the capture")
    if img.dtype != np.uint16 or img.ndim != 2:
        raise MultispectralDataError(f"multispectral image {path} is {img.dtype} with shape {img.shape}; "
                                     "expected a 16-bit single-channel PNG")
    return img.astype(np.float32) / float(2 ** (16 - full_scale_bits))


def load_cube(session: Session, chart_name: str, *, ctx: Progress | None = None) -> MultispectralCube:
    """Read and merge the multispectral capture of ``chart_name`` (every band, every exposure).

    Raises :class:`MultispectralDataError` naming what is missing: the capture, a band (of the
    33 of :data:`studio.core.spectra.WAVELENGTHS`), an exposure of a band (each band must have as
    many as the others), an image file, or the factory calibration.
    """
    ctx = as_progress(ctx)
    caps = [m for m in session.manifest.calibration.multispectral if m.chart == chart_name]
    if not caps:
        have = sorted({m.chart for m in session.manifest.calibration.multispectral}) or ["none"]
        raise MultispectralDataError(f"the session has no multispectral capture of chart {chart_name} "
                                     f"(captured: {', '.join(have)}): capture it with the multispectral camera")
    cap = caps[0]
    by_band: dict[float, list] = defaultdict(list)
    for im in cap.images:
        by_band[round(float(im.band_nm), 1)].append(im)
    missing = [int(w) for w in WAVELENGTHS if round(float(w), 1) not in by_band]
    if missing:
        raise MultispectralDataError(f"multispectral capture of {chart_name} lacks band(s) "
                                     f"{', '.join(f'{w} nm' for w in missing)}: recapture them")
    n_exp = max(len(v) for v in by_band.values())
    short = {b: sorted(im.exposure_ms for im in v) for b, v in by_band.items() if len(v) < n_exp}
    if short:
        desc = "; ".join(f"{b:g} nm has {len(e)} ({', '.join(f'{x:g} ms' for x in e)})"
                         for b, e in sorted(short.items()))
        raise MultispectralDataError(f"multispectral capture of {chart_name}: every band needs {n_exp} "
                                     f"exposures, but {desc}: recapture the missing exposure(s)")
    if cap.calibration is None:
        raise MultispectralDataError(f"multispectral capture of {chart_name} has no factory calibration "
                                     "(per-band sensitivity): add the device's calibration file to the session")
    try:
        cal = json.loads(session.path(cap.calibration).read_text())
        sens = np.asarray(cal["sensitivity"], dtype=np.float64)
        cal_wl = np.asarray(cal["wavelengths_nm"], dtype=np.float64)
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise MultispectralDataError(f"multispectral calibration {cap.calibration} is unreadable ({exc}): "
                                     "add the device's calibration file again") from None
    if sens.shape != WAVELENGTHS.shape or not np.allclose(cal_wl, WAVELENGTHS) or np.any(sens <= 0):
        raise MultispectralDataError(f"multispectral calibration {cap.calibration}: expected a positive "
                                     f"sensitivity at the {len(WAVELENGTHS)} bands 400–720 nm")
    counts = float(cal.get("counts_per_unit", 1.0))
    bits = int(cap.bit_depth)
    full = float(2 ** bits - 1)
    hdr, sat, longest, expos = [], [], [], []
    for b, wl in enumerate(WAVELENGTHS):
        ims = sorted(by_band[round(float(wl), 1)], key=lambda im: im.exposure_ms)
        stack = np.stack([_read_png(session.path(im.path), bits) for im in ims])
        if stack.shape[1:] != (hdr[0].shape if hdr else stack.shape[1:]):
            raise MultispectralDataError(f"multispectral band {wl:g} nm: images of {stack.shape[2]}×{stack.shape[1]}, "
                                         f"other bands {hdr[0].shape[1]}×{hdr[0].shape[0]}")
        t = np.array([im.exposure_ms for im in ims], dtype=np.float64)
        if np.any(t <= 0):
            raise MultispectralDataError(f"multispectral band {wl:g} nm has a non-positive exposure time")
        x, clipped = merge_robertson(stack, t, full)
        hdr.append(x)
        sat.append(clipped)
        longest.append(stack[-1])
        expos.append(t)
        ctx.progress((b + 1) / len(WAVELENGTHS), f"multispectral {chart_name}: {int(wl)} nm")
    hdr_a = np.stack(hdr)
    radiance = (hdr_a / (counts * sens[:, None, None])).astype(np.float32)
    return MultispectralCube(chart_name, hdr_a, radiance, np.stack(sat), np.stack(longest), np.stack(expos),
                             sens, WAVELENGTHS.copy())


def detection_image(cube: MultispectralCube) -> np.ndarray:
    """(H, W) float32 in [0, 1]: the bands summed, each scaled by its 99.5th percentile first.

    Scaling each band gives every band the same say (the blue bands are dim: low sensitivity and
    light), so the chart's patches show with their mean reflectance across the spectrum.
    """
    scaled = cube.hdr / np.maximum(np.percentile(cube.hdr, 99.5, axis=(1, 2)), 1e-12)[:, None, None]
    img = scaled.mean(axis=0)
    return np.clip(img / max(float(np.percentile(img, 99.5)), 1e-12), 0.0, 1.0).astype(np.float32)


def _expected_grey(chart: Chart) -> np.ndarray:
    """(P, 1): what :func:`detection_image` should show of each patch (mean band-normalised reflectance)."""
    return (chart.spectra / np.maximum(chart.spectra.max(axis=0), 1e-12)).mean(axis=1)[:, None]


def patch_radiance(cube: MultispectralCube, detection: ChartDetection) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(P, 33) radiance, (P, 33) std and (P, 33) band flags of every patch located by ``detection``."""
    chart = get_chart(cube.chart)
    P, B = len(chart.spectra), len(cube.wavelengths)
    rad, std = np.empty((P, B)), np.empty((P, B))
    flags = np.empty((P, B), dtype=object)
    for b in range(B):
        stack = np.stack([cube.radiance[b], cube.saturated[b].astype(np.float32), cube.dn_longest[b]], axis=2)
        s = sample_patches(stack, detection, chart, saturated=np.inf, clip=np.inf, dark=-np.inf)
        rad[:, b], std[:, b] = s.mean[:, 0], s.std[:, 0]
        for p in range(P):
            if s.flags[p] == "outside":
                flags[p, b] = "outside"
            elif s.mean[p, 1] > 0.02:
                flags[p, b] = "saturated"
            elif s.mean[p, 2] < DARK_DN:
                flags[p, b] = "dark"
            else:
                flags[p, b] = "ok"
    return rad, std, flags


def neutral_patches(chart: Chart) -> list[int]:
    """Indices of the chart's light, near-neutral patches (reflectance mean ≥ 0.15, spread ≤ 8 %)."""
    s = chart.spectra
    chroma = s.std(axis=1) / np.maximum(s.mean(axis=1), 1e-12)
    keep = (s.mean(axis=1) >= NEUTRAL_MIN_REFLECTANCE) & (chroma <= NEUTRAL_MAX_CHROMA)
    return [int(p) for p in np.flatnonzero(keep)]


def light_spectrum(radiance: np.ndarray, chart: Chart, usable: np.ndarray,
                   patches: list[int] | None = None) -> tuple[np.ndarray, list[int]]:
    """(33,) the light's relative spectrum (1 at 560 nm) and the patches it came from.

    ``radiance`` (P, 33); ``usable`` (P,) bool; ``patches``: the reference patches (default: the
    chart's light near-neutral ones, :func:`neutral_patches`). Each patch's ratio radiance/ρ is
    normalised to its mean, the median over patches taken, and the result scaled to 1 at 560 nm.
    """
    ref = [p for p in (neutral_patches(chart) if patches is None else patches) if usable[p]]
    if not ref:
        raise CalibrationInputError(f"chart {chart.name}: no usable patch of known reflectance for the light's "
                                    "spectrum (all the white and grey patches are flagged): recapture with "
                                    "another exposure")
    ratio = radiance[ref] / np.maximum(chart.spectra[ref], 1e-6)
    ratio /= ratio.mean(axis=1, keepdims=True)
    light = np.median(ratio, axis=0)
    i560 = int(np.argmin(np.abs(WAVELENGTHS - 560.0)))
    return light / light[i560], ref


def measure_multispectral(session: Session, chart_name: str, *, manual=None, reference_patches: list[int] | None = None,
                          ctx: Progress | None = None) -> PatchRadiance:
    """Each patch's spectral radiance (P, 33) and the light's spectrum from the multispectral capture.

    ``manual``: a :class:`ChartDetection` or (4, 2) clicked corners (TL, TR, BR, BL of the patch
    grid) in the multispectral image, used instead of detection. ``reference_patches``: patches
    for the light (default: the light neutral ones). ``ctx``: job context (progress, cancel).
    Raises :class:`MultispectralDataError` (missing data), :class:`ChartNotFound` /
    :class:`WrongChart` (detection; click the corners and pass them as ``manual``).
    """
    chart = get_chart(chart_name)
    ctx = as_progress(ctx)
    cube = load_cube(session, chart_name, ctx=ctx.subrange(0.0, 0.8))
    if isinstance(manual, ChartDetection):
        detection = manual
    elif manual is not None:
        detection = detection_from_corners(manual, chart_name, cube.image_size, camera=cube.camera)
    else:
        detection = detect_chart(detection_image(cube), chart_name, camera=cube.camera,
                                 expected=_expected_grey(chart))
    if tuple(detection.image_size) != cube.image_size:
        raise CalibrationInputError(f"the chart corners given for the multispectral camera belong to a "
                                    f"{detection.image_size[0]}×{detection.image_size[1]} image, its images are "
                                    f"{cube.image_size[0]}×{cube.image_size[1]}: click them again")
    ctx.progress(0.9, f"multispectral {chart_name}: sampling the patches")
    rad, std, band_flags = patch_radiance(cube, detection)
    flags = []
    for p in range(len(rad)):
        row = set(band_flags[p])
        flags.append(next((f for f in ("outside", "saturated", "dark") if f in row), "ok"))
    light, used = light_spectrum(rad, chart, np.array([f == "ok" for f in flags]), reference_patches)
    ctx.progress(1.0, f"multispectral {chart_name}: done")
    return PatchRadiance(chart_name, rad, std, band_flags, flags, light, used, detection)
