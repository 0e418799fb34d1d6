"""Procedural spatial skin maps of the virtual subject, in UV space.

:func:`make_skin_maps` returns the chromophore, specular and detail maps of the face laid out by
:mod:`studio.synth.face_layout` (see there for the UV convention: ``a[i, j]`` samples
``u = (j+½)/size``, ``v = 1 − (i+½)/size``; 1 UV unit = 225 mm of skin). All features are placed
in face millimetres from the seed alone, so maps of one seed at different sizes show the same face
(a larger size only resolves finer detail).

Maps, units and ranges (float32, (size, size)):

``melanin``
    Epidermal melanosome volume fraction (the skin model's ``melanin``). Base skin
    0.02–0.07 (Jacques 1998: 1.3–6.3 % for light skin; the skin model's default, 0.043, is the
    median of the Xiao et al. 2016 spectra), slightly higher on sun-exposed nose, forehead and
    cheekbones and under the eyes, lower on the lip vermilion (≈ 0.75×). Freckles (ephelides,
    1–4 mm, clustered on the nose and cheeks) add 0.01–0.04; a few moles (melanocytic naevi,
    2–6 mm) reach 0.12–0.25. Eyebrow hair is represented as melanin up to ≈ 0.3 (a stand-in: the
    skin model has no hair).
``hemoglobin``
    Dermal whole-blood volume fraction (the skin model's ``hemoglobin``). Base 0.004–0.008
    (model default 0.006); cheeks, nose and chin redder (to ≈ 0.012), lips ≈ 0.017–0.021
    (Jimenez et al. 2010, Fig. 4: hemoglobin maps of real faces are highest on the lips, nose and
    cheeks); a superficial capillary network (telangiectasia-like ridges, strongest on the cheeks
    and alae) adds up to ≈ 0.004. Clipped to [0.002, 0.022].
``specular``
    Specular weight ρ_s: the ``w_s`` of the pixel convention (:mod:`studio.core.primaries`) that
    the surface would show at the peak of a mirror-aligned lobe; renderers multiply it by the
    lobe shape (≤ 1). 0.02–0.04 on dry skin, up to ≈ 0.10 on the oily T-zone (forehead, nose,
    chin; sebum), ≈ 0.08 on the moist lips, ≈ 0.01 on brow hair, 0.15 on the wet eyes.
``detail``
    Pore-scale albedo modulation, dimensionless, mean ≈ 1 (0.8–1.1): pores (≈ 0.1–0.25 mm dark
    dots, densest on the nose and cheeks), fine wrinkles (forehead lines, crow's feet) and
    micro-relief noise. Multiply the diffuse weight by it; it gives stereo its texture to match.
``regions``
    Soft masks in [0, 1] named in :data:`~studio.synth.face_layout.REGION_NAMES`.

Deterministic for ``(seed, parameters)``; vectorised numpy/scipy (1024² in ≈ 0.45 s on one core).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy import fft as sfft
from scipy import ndimage

from studio.synth.face_layout import (DEFAULT_LAYOUT, UV_SPAN_MM, Y_OFFSET_MM, FaceLayout, mm_to_uv,
                                      uv_grid, uv_to_mm)

__all__ = ["SkinMaps", "make_skin_maps", "MELANIN_RANGE", "HEMOGLOBIN_RANGE"]

#: Range of the melanin map (volume fraction): skin to moles and brow hair.
MELANIN_RANGE = (0.01, 0.35)
#: Range of the hemoglobin map (blood volume fraction).
HEMOGLOBIN_RANGE = (0.002, 0.022)


@dataclass
class SkinMaps:
    """Spatial skin maps in UV (see the module docstring for units and ranges)."""

    melanin: np.ndarray      # (size, size) float32, volume fraction
    hemoglobin: np.ndarray   # (size, size) float32, volume fraction
    specular: np.ndarray     # (size, size) float32, peak specular weight w_s
    detail: np.ndarray       # (size, size) float32, albedo modulation, mean ≈ 1
    regions: dict[str, np.ndarray] = field(default_factory=dict)  # name → (size, size) in [0, 1]
    seed: int = 0

    @property
    def size(self) -> int:
        return int(self.melanin.shape[0])

    def arrays(self) -> dict[str, np.ndarray]:
        """The four value maps by name (not the region masks)."""
        return {"melanin": self.melanin, "hemoglobin": self.hemoglobin,
                "specular": self.specular, "detail": self.detail}


# -- noise ---------------------------------------------------------------------------------------
def _band_noise(rng: np.random.Generator, size: int, f_lo: float, f_hi: float,
                aspect: float = 1.0) -> np.ndarray:
    """Band-limited Gaussian noise, unit variance, periodic over the UV square.

    Spectral synthesis: random complex coefficients on the integer frequencies (cycles per UV
    unit) with ``f_lo ≤ |f| ≤ f_hi`` (``aspect`` > 1 stretches features along u). The coefficients
    depend on the seed only, so every ``size`` samples the same field; frequencies above the
    size's Nyquist limit are dropped (an exact low-pass, no aliasing).
    """
    k = int(np.ceil(f_hi))
    f = np.arange(-k, k + 1)
    fy, fx = np.meshgrid(f, f, indexing="ij")
    radius = np.hypot(fx * aspect, fy)
    coef = (rng.standard_normal(radius.shape) + 1j * rng.standard_normal(radius.shape))
    weight = ((radius >= f_lo) & (radius <= f_hi)).astype(float)
    weight[k, k] = 0.0
    coef *= weight / np.sqrt(max((weight ** 2).sum(), 1.0))  # real part then has unit variance
    nyq = (size - 1) // 2
    keep = (np.abs(fx) <= nyq) & (np.abs(fy) <= nyq)
    spec = np.zeros((size, size), dtype=np.complex64)
    # row = v frequency (rows run downwards in v; the sign does not matter for noise)
    spec[fy[keep] % size, fx[keep] % size] = coef[keep]
    return sfft.ifft2(spec, norm="forward", workers=-1).real.astype(np.float32)


def _splat(size: int, x_mm, y_mm, radius_mm, amplitude, profile: str = "gauss") -> np.ndarray:
    """Sum of round spots (centres and radii in face mm) rendered on the UV grid.

    ``profile`` "gauss" (σ = radius) or "disc" (a soft-edged disc of that radius). Spots smaller
    than a texel are kept as a texel-sized blur so they never vanish from small maps.
    """
    out = np.zeros((size, size), dtype=np.float32)
    mm_per_texel = UV_SPAN_MM / size
    u, v = mm_to_uv(np.asarray(x_mm), np.asarray(y_mm))
    cj = u * size - 0.5
    ci = (1.0 - v) * size - 0.5
    for j0, i0, r, a in zip(cj, ci, np.asarray(radius_mm), np.asarray(amplitude)):
        rp = max(r / mm_per_texel, 0.6)
        half = int(np.ceil(3.0 * rp)) + 1
        ja, jb = max(int(j0) - half, 0), min(int(j0) + half + 2, size)
        ia, ib = max(int(i0) - half, 0), min(int(i0) + half + 2, size)
        if ja >= jb or ia >= ib:
            continue
        dj = np.arange(ja, jb, dtype=np.float32) - j0
        di = np.arange(ia, ib, dtype=np.float32) - i0
        d2 = (di[:, None] ** 2 + dj[None, :] ** 2) / (rp * rp)
        if profile == "gauss":
            spot = np.exp(-0.5 * d2)
        else:
            spot = np.clip((1.0 - np.sqrt(d2)) / 0.25 + 0.5, 0.0, 1.0)
        out[ia:ib, ja:jb] += a * spot
    return out


def _sample_points(rng: np.random.Generator, n: int, density, layout: FaceLayout,
                   x_range=(-UV_SPAN_MM / 2, UV_SPAN_MM / 2),
                   y_range=(Y_OFFSET_MM, Y_OFFSET_MM + UV_SPAN_MM)) -> tuple[np.ndarray, np.ndarray]:
    """``n`` points (face mm) drawn with probability ∝ ``density(regions)`` (rejection sampling)."""
    xs, ys = [], []
    got = 0
    for _ in range(200):
        if got >= n:
            break
        m = max(4 * (n - got), 64)
        x = rng.uniform(*x_range, m)
        y = rng.uniform(*y_range, m)
        p = np.clip(density(layout.regions(x, y)), 0.0, 1.0)
        ok = rng.uniform(size=m) < p
        xs.append(x[ok])
        ys.append(y[ok])
        got += int(ok.sum())
    x = np.concatenate(xs)[:n] if xs else np.zeros(0)
    y = np.concatenate(ys)[:n] if ys else np.zeros(0)
    return x, y


def _pores(rng: np.random.Generator, size: int, layout: FaceLayout, count: int) -> np.ndarray:
    """Pore darkening field in [0, 1] (1 at a pore centre), σ ≈ 0.08–0.15 mm, at least 0.6 texel."""
    x, y = _sample_points(rng, count, lambda r: 0.25 + 0.75 * np.maximum(r["nose"], r["cheeks"])
                          + 0.3 * r["chin"] - 0.9 * r["lips"] - r["eyes"] - 0.8 * r["brows"], layout)
    u, v = mm_to_uv(x, y)
    j = np.clip((u * size).astype(np.int64), 0, size - 1)
    i = np.clip(((1.0 - v) * size).astype(np.int64), 0, size - 1)
    field_ = np.zeros((size, size), dtype=np.float32)
    np.add.at(field_, (i, j), rng.uniform(0.5, 1.0, x.size).astype(np.float32))
    sigma_px = max(0.11 / (UV_SPAN_MM / size), 0.6)
    blurred = ndimage.gaussian_filter(field_, sigma_px, mode="wrap")
    return blurred * np.float32(2.0 * np.pi * sigma_px ** 2)  # peak ≈ the impulse weight


# -- the maps ------------------------------------------------------------------------------------
def make_skin_maps(size: int, seed: int, *, melanin_base: float = 0.043,
                   hemoglobin_base: float = 0.006, freckles: float = 1.0, moles: int = 4,
                   pores: float = 1.0, layout: FaceLayout | None = None) -> SkinMaps:
    """Procedural skin maps of the virtual face (units and ranges: module docstring).

    Parameters
    ----------
    size : texels per side (≥ 8). 1024 resolves pores (0.22 mm per texel).
    seed : the subject; the same seed gives the same face at every size.
    melanin_base : base epidermal melanin volume fraction (0.02–0.07 light skin; ≤ 0.43 dark).
    hemoglobin_base : base dermal blood volume fraction (0.002–0.01).
    freckles : freckle density scale (0 = none; 1 ≈ 220 freckles).
    moles : number of moles.
    pores : pore density scale (1 ≈ 60,000 pores over the chart).
    layout : the face layout (default :data:`~studio.synth.face_layout.DEFAULT_LAYOUT`).
    """
    if isinstance(size, bool) or int(size) != size or size < 8:
        raise ValueError(f"size must be an integer ≥ 8 texels, got {size!r}")
    size = int(size)
    if not (0.0 < melanin_base <= 0.5):
        raise ValueError(f"melanin_base must be a volume fraction in (0, 0.5], got {melanin_base}")
    if not (0.0 < hemoglobin_base <= 0.1):
        raise ValueError(f"hemoglobin_base must be a volume fraction in (0, 0.1], got {hemoglobin_base}")
    if freckles < 0 or pores < 0 or moles < 0:
        raise ValueError("freckles, pores and moles must be ≥ 0")
    layout = layout or DEFAULT_LAYOUT
    streams = [np.random.default_rng(s) for s in np.random.SeedSequence(int(seed)).spawn(9)]
    r_mel, r_hb, r_vasc, r_freck, r_mole, r_pore, r_detail, r_spec, r_brow = streams

    u, v = uv_grid(size)
    x, y = uv_to_mm(u, v)
    reg = layout.regions(x, y)
    f32 = np.float32

    # melanin -----------------------------------------------------------------------------
    mel_var = _band_noise(r_mel, size, 1.0, 6.0) * 0.5 + _band_noise(r_mel, size, 6.0, 20.0) * 0.5
    sun = np.maximum.reduce([reg["nose"], reg["forehead"] * 0.7, reg["cheeks"] * 0.6])
    mel = melanin_base * (1.0 + 0.10 * mel_var) * (1.0 + 0.15 * sun + 0.12 * reg["under_eyes"]
                                                  + 0.05 * reg["eyelids"])
    mel *= 1.0 - 0.25 * reg["lips"]
    n_fr = int(round(220 * freckles))
    fx, fy = _sample_points(r_freck, n_fr, lambda r: 0.05 + 0.95 * np.maximum(
        r["nose"] * 0.9, r["cheeks"]) + 0.3 * r["forehead"] - r["lips"] - r["eyes"], layout)
    f_rad = r_freck.uniform(0.5, 2.0, fx.size) * 0.6  # Gaussian σ of a 1–4 mm spot
    f_amp = r_freck.uniform(0.01, 0.04, fx.size)
    mel += _splat(size, fx, fy, f_rad, f_amp, "gauss")
    mx, my = _sample_points(r_mole, int(moles), lambda r: r["face"] * (1 - r["eyes"]) * (1 - r["lips"])
                            * (1 - r["brows"]) * (1 - 0.7 * r["nose"]), layout)
    m_rad = r_mole.uniform(1.0, 3.0, mx.size)
    m_amp = r_mole.uniform(0.12, 0.25, mx.size)
    moles_field = _splat(size, mx, my, m_rad, np.ones_like(m_amp), "disc")
    mole_level = _splat(size, mx, my, m_rad, m_amp, "disc")
    mel = mel * (1.0 - np.clip(moles_field, 0, 1)) + mole_level
    # brow hair: strokes along the brow (features stretched along u)
    strokes = 0.5 + 0.5 * np.tanh(1.5 * _band_noise(r_brow, size, 20.0, 90.0, aspect=0.25))
    mel = mel + reg["brows"] * (0.05 + 0.25 * strokes) * 1.0
    mel = np.clip(mel, *MELANIN_RANGE)

    # hemoglobin --------------------------------------------------------------------------
    hb_var = _band_noise(r_hb, size, 1.0, 8.0)
    hb = hemoglobin_base * (1.0 + 0.12 * hb_var)
    hb += 0.0055 * reg["cheeks"] + 0.0045 * reg["nose"] + 0.0025 * reg["chin"]
    hb += 0.0015 * reg["eyelids"] + 0.001 * reg["forehead"]
    # capillary network: ridges of band-limited noise, 1 − |n| sharpened
    ridge = (1.0 - np.abs(_band_noise(r_vasc, size, 10.0, 40.0))).clip(0, 1) ** 10
    ridge2 = (1.0 - np.abs(_band_noise(r_vasc, size, 25.0, 70.0))).clip(0, 1) ** 14
    vessel_w = 0.25 + 0.75 * np.maximum(reg["cheeks"], reg["nose"]) + 0.5 * reg["eyelids"]
    hb += 0.004 * vessel_w * np.maximum(ridge, 0.7 * ridge2)
    lips = reg["lips"]
    hb = hb * (1.0 - lips) + lips * (0.019 + 0.0015 * hb_var)
    hb = np.clip(hb, *HEMOGLOBIN_RANGE)

    # specular ----------------------------------------------------------------------------
    spec_var = _band_noise(r_spec, size, 2.0, 16.0)
    spec = 0.03 * (1.0 + 0.25 * spec_var) + 0.065 * reg["t_zone"] + 0.05 * lips
    spec = spec * (1.0 - 0.75 * reg["brows"])
    # detail ------------------------------------------------------------------------------
    pore = _pores(r_pore, size, layout, int(round(60000 * pores)))
    micro = _band_noise(r_detail, size, 40.0, 160.0)
    # wrinkles: forehead lines (horizontal) and crow's feet (radiating from the outer canthi)
    fh_lines = np.exp(-0.5 * (np.sin(2 * np.pi * (y - 30.0) / 9.0
                                     + 0.8 * _band_noise(r_detail, size, 1.0, 4.0)) / 0.18) ** 2)
    fh_lines *= reg["forehead"] * 0.6
    ax = np.abs(x)
    ang = np.arctan2(y - layout.eye_y, ax - (layout.eye_x + layout.eye_rx))
    dist = np.hypot(ax - (layout.eye_x + layout.eye_rx), y - layout.eye_y)
    crow = (np.exp(-0.5 * (np.sin(ang * 9.0) / 0.2) ** 2)
            * np.exp(-0.5 * ((dist - 9.0) / 5.0) ** 2) * (np.abs(ang) < 1.0) * 0.5)
    detail = (1.0 + 0.03 * micro - 0.18 * np.clip(pore, 0.0, 1.0) - 0.06 * (fh_lines + crow))
    detail = detail * (1.0 - 0.5 * reg["eyes"]) + 0.5 * reg["eyes"] * (1.0 + 0.03 * micro)
    spec = spec * (1.0 - 0.5 * np.clip(pore, 0, 1))
    spec = spec * (1.0 - reg["eyes"]) + 0.15 * reg["eyes"]
    spec = np.clip(spec, 0.0, 1.0)

    return SkinMaps(melanin=np.ascontiguousarray(mel, dtype=f32),
                    hemoglobin=np.ascontiguousarray(hb, dtype=f32),
                    specular=np.ascontiguousarray(spec, dtype=f32),
                    detail=np.ascontiguousarray(np.clip(detail, 0.5, 1.2), dtype=f32),
                    regions={k: np.ascontiguousarray(m, dtype=f32) for k, m in reg.items()},
                    seed=int(seed))
