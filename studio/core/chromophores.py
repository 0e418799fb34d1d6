"""Hemoglobin and melanin maps from six-primary texels, robust to specular reflection.

Per texel, solve I = w_d·LUT(Cm, Ch) + w_s·E (thesis §3.3-3.4) for melanin Cm, hemoglobin Ch,
diffuse weight w_d (shading × albedo scale) and specular weight w_s, where LUT are the
:class:`~studio.core.primaries.SixPrimaryModel` lookup surfaces and E = (1, …, 1) is the light
colour in the white-balanced pixel convention (see :mod:`studio.core.primaries`).

Modes
-----
``"six"``      all four unknowns from RGB + RfGfBf (the thesis's method).
``"three"``    RGB only with w_s = 0: the baseline of cross-polarised systems; biased by specular.
``"temporal"`` melanin held per texel from a ``reference`` result (melanin is static over hours to
               weeks, Park et al. 2002, thesis ch. 3), solving only Ch, w_d, w_s per frame: far
               better conditioned (science notes §3).

Each texel also gets an RMS residual (linear pixel units) and a 1-σ uncertainty of hemoglobin
from the Gauss-Newton covariance σ²(JᵀJ)⁻¹ with σ = ``noise`` (the per-channel pixel noise, linear
units): the Cramér-Rao bound at the solution. NaN/inf, zero/negative and saturated texels are
masked (NaN outputs) and counted by reason in ``status``; nothing masked propagates.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from studio.core import inversion_kernel as IK
from studio.core.primaries import SixPrimaryModel

__all__ = ["invert", "prepare", "ChromophoreMaps", "MODES", "STATUS_NAMES", "DEFAULT_NOISE"]

#: Default per-channel pixel noise σ (linear units): 0.5 % of a typical skin value (~0.3),
#: what 8-10 bit camcorder footage averaged into a texture shows. Set it from your data.
DEFAULT_NOISE = 0.0015

MODES = {"six": IK.MODE_SIX, "three": IK.MODE_THREE, "temporal": IK.MODE_TEMPORAL}
STATUS_NAMES = IK.STATUS_NAMES
_BLOCK = 1 << 18  # texels per kernel call: progress and cancel at least every ~50 ms


@dataclass
class ChromophoreMaps:
    """Per-texel result of :func:`invert`; every map has the input's spatial shape.

    hemoglobin, melanin: volume fractions; diffuse (w_d), specular (w_s): pixel units;
    residual: RMS over the channels used (pixel units); uncertainty: 1-σ of hemoglobin
    (volume fraction); melanin_uncertainty: 1-σ of melanin (NaN in temporal mode, where it is
    fixed); status: uint8 codes (:data:`STATUS_NAMES`), 0 = ok, 4 = clamped at the lookup range;
    """

    hemoglobin: np.ndarray
    melanin: np.ndarray
    diffuse: np.ndarray
    specular: np.ndarray
    residual: np.ndarray
    uncertainty: np.ndarray
    melanin_uncertainty: np.ndarray
    status: np.ndarray
    mode: str
    noise: float
    model_name: str = ""
    seconds: float = 0.0
    #: lookup coordinates (u, v) of the solution, reused as the start of temporal inversions
    coordinates: tuple[np.ndarray, np.ndarray] | None = None
    extra: dict = field(default_factory=dict)

    MAP_NAMES = ("hemoglobin", "melanin", "specular", "diffuse", "residual", "uncertainty")

    @property
    def shape(self) -> tuple[int, ...]:
        return self.hemoglobin.shape

    @property
    def valid(self) -> np.ndarray:
        """Texels with a solution (status ok or clamped at the range limit)."""
        return (self.status == IK.STATUS_OK) | (self.status == IK.STATUS_RANGE)

    def counts(self) -> dict[str, int]:
        """Number of texels per status name (only the statuses that occur)."""
        codes, n = np.unique(self.status, return_counts=True)
        return {STATUS_NAMES[int(c)]: int(k) for c, k in zip(codes, n)}

    def summary(self) -> dict:
        v = self.valid
        out = {"mode": self.mode, "texels": int(self.status.size), "solved": int(v.sum()),
               "status": self.counts(), "seconds": round(self.seconds, 4)}
        if v.any():
            for name in ("hemoglobin", "melanin", "specular", "residual", "uncertainty"):
                vals = getattr(self, name)[v]
                vals = vals[np.isfinite(vals)]
                if vals.size:
                    out[name] = {"median": float(np.median(vals)), "p5": float(np.percentile(vals, 5)),
                                 "p95": float(np.percentile(vals, 95))}
        return out


# -- starting-point tables ----------------------------------------------------------------------
@dataclass(frozen=True)
class _StartTable:
    """Invariant-feature chart → up to K candidate (u, v) per cell (see inversion_kernel)."""

    mean: np.ndarray  # (6,)
    axes: np.ndarray  # (2, 6)
    q_lo: np.ndarray  # (2,)
    q_inv_step: np.ndarray  # (2,)
    cand: np.ndarray  # (Q, Q, K, 2), u < 0 ends a list


def _node_features(lut: np.ndarray, mode: int) -> np.ndarray:
    """Features of LUT values invariant to w_d (and to w_s except in three-channel mode)."""
    if mode == IK.MODE_THREE:
        rgb = lut[..., :3]
        f = rgb / rgb.sum(axis=-1, keepdims=True)
        return np.concatenate([f, np.zeros(f.shape[:-1] + (3,))], axis=-1)
    d = lut - lut.mean(axis=-1, keepdims=True)
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


def _build_start_table(model: SixPrimaryModel, mode: int, size: int = 96, k_max: int = 4,
                       min_sep: float = 0.08) -> _StartTable:
    """Chart the invariant features by their two principal coordinates; list per cell the distinct
    (u, v) (more than ``min_sep`` apart) of LUT nodes falling in or next to it, nearest first."""
    from scipy.ndimage import distance_transform_edt

    ax = model.axes
    lut = model.lut[::2, ::2]
    uu, vv = np.meshgrid(ax.u[::2], ax.v[::2], indexing="ij")
    f = _node_features(lut, mode).reshape(-1, 6)
    uv = np.stack([uu.ravel(), vv.ravel()], axis=1)
    ok = np.all(np.isfinite(f), axis=1)
    f, uv = f[ok], uv[ok]
    mean = f.mean(axis=0)
    axes = np.linalg.svd(f - mean, full_matrices=False)[2][:2]
    q = (f - mean) @ axes.T
    lo, hi = q.min(axis=0), q.max(axis=0)
    pad = 0.02 * (hi - lo)
    lo, hi = lo - pad, hi + pad
    step = (hi - lo) / (size - 1)
    g = (q - lo) / step
    cand = np.full((size, size, k_max, 2), -1.0)
    # each node votes for its cell and the 8 neighbours (tolerates noise and the chart's coarseness)
    gi = np.rint(g).astype(int)
    cells, nodes, dists = [], [], []
    for di in (-1, 0, 1):
        for dj in (-1, 0, 1):
            ci, cj = gi[:, 0] + di, gi[:, 1] + dj
            inside = (ci >= 0) & (ci < size) & (cj >= 0) & (cj < size)
            cells.append(ci[inside] * size + cj[inside])
            nodes.append(np.flatnonzero(inside))
            dists.append(np.hypot(g[inside, 0] - ci[inside], g[inside, 1] - cj[inside]))
    cells, nodes, dists = map(np.concatenate, (cells, nodes, dists))
    order = np.lexsort((dists, cells))
    cells, nodes = cells[order], nodes[order]
    bounds = np.flatnonzero(np.diff(cells)) + 1
    for grp in np.split(np.arange(cells.size), bounds):
        cell = cells[grp[0]]
        picked: list[np.ndarray] = []
        for node in nodes[grp]:
            p = uv[node]
            if all(np.abs(p - o).sum() > min_sep for o in picked):
                picked.append(p)
                if len(picked) == k_max:
                    break
        cand[cell // size, cell % size, : len(picked)] = picked
    empty = cand[..., 0, 0] < 0
    if empty.any():  # cells no node reaches: copy the nearest filled cell's list
        _, (ii, jj) = distance_transform_edt(empty, return_indices=True)
        cand = cand[ii, jj]
    # float32: half the cache footprint (295 kB) of a table read at random on population textures
    return _StartTable(mean, axes, lo, 1.0 / step, np.ascontiguousarray(cand, dtype=np.float32))


def _start_table(model: SixPrimaryModel, mode: int) -> _StartTable:
    cache = model.__dict__.setdefault("_inversion_tables", {})
    key = IK.MODE_THREE if mode == IK.MODE_THREE else IK.MODE_SIX
    if key not in cache:
        cache[key] = _build_start_table(model, key)
    return cache[key]


def _lut32(model: SixPrimaryModel) -> np.ndarray:
    cache = model.__dict__.setdefault("_inversion_tables", {})
    if "lut32" not in cache:
        cache["lut32"] = np.ascontiguousarray(model.lut, dtype=np.float32)
    return cache["lut32"]


def _reference_coordinates(reference, model: SixPrimaryModel, shape: tuple[int, ...]):
    """Temporal mode's per-texel (u, v) from a reference result (or melanin map): float32 (N,)."""
    if reference is None:
        raise ValueError("temporal mode needs a reference (a ChromophoreMaps of a reference frame, "
                         "or its melanin map)")
    if isinstance(reference, ChromophoreMaps):
        if reference.shape != shape:
            raise ValueError(f"reference maps have shape {reference.shape}, texels {shape}: "
                             "the reference must come from the same texture layout")
        if reference.coordinates is not None and reference.model_name == model.name:
            u, v = reference.coordinates
        else:
            u, v = model.u_from_melanin(reference.melanin), model.v_from_hemoglobin(reference.hemoglobin)
            u = np.where(np.isfinite(reference.melanin), u, np.nan)
            v = np.where(np.isfinite(reference.hemoglobin), v, np.nan)
    else:
        mel = np.asarray(reference, dtype=float)
        if mel.shape != shape:
            raise ValueError(f"reference melanin has shape {mel.shape}, texels {shape}: "
                             "the reference must come from the same texture layout")
        u = np.where(np.isfinite(mel), model.u_from_melanin(np.nan_to_num(mel)), np.nan)
        v = np.full(shape, np.nan)
    return (np.ascontiguousarray(u, dtype=np.float32).reshape(-1),
            np.ascontiguousarray(v, dtype=np.float32).reshape(-1))


# -- inversion -----------------------------------------------------------------------------------
def prepare(model: SixPrimaryModel) -> None:
    """Build a model's lookup surfaces and start tables now (~1-2 s) rather than on first use."""
    _lut32(model)
    _start_table(model, IK.MODE_SIX)
    _start_table(model, IK.MODE_THREE)


def invert(pixels, model: SixPrimaryModel, mode: str = "six", reference=None, *,
           noise: float = DEFAULT_NOISE, saturation: float | None = None, iterations: int = 12,
           progress: Callable[[float, str], None] | None = None) -> ChromophoreMaps:
    """Invert six-primary texels to hemoglobin, melanin, diffuse and specular maps.

    Parameters
    ----------
    pixels : (..., 6) linear white-balanced values (R, G, B, Rf, Gf, Bf), see
        :mod:`studio.core.primaries` for the convention. In ``"three"`` mode the filtered
        channels may be absent ((..., 3) input).
    model : the camera pair's :class:`SixPrimaryModel`.
    mode : ``"six"``, ``"three"`` or ``"temporal"``.
    reference : temporal mode only: a :class:`ChromophoreMaps` of a reference frame of the same
        texture layout (its melanin is held, its hemoglobin is the starting point), or an array of
        melanin volume fractions with the maps' shape.
    noise : per-channel pixel noise σ (linear units) for the uncertainty maps.
    saturation : texels with any channel ≥ this are masked as saturated (default: none).
    iterations : at most this many Gauss-Newton iterations per texel (stops when converged).
    progress : ``progress(fraction, message)`` between blocks of texels; may raise to cancel.
    """
    import time

    if mode not in MODES:
        raise ValueError(f"mode must be one of {sorted(MODES)}, got {mode!r}")
    kmode = MODES[mode]
    px = np.asarray(pixels)
    if px.ndim < 1 or px.shape[-1] not in (3, 6):
        raise ValueError(f"pixels must have 6 channels (R, G, B, Rf, Gf, Bf) on the last axis, got shape {px.shape}")
    if px.shape[-1] == 3:
        if kmode != IK.MODE_THREE:
            raise ValueError(f"mode {mode!r} needs six channels; got three (use mode='three')")
        px = np.concatenate([px, np.ones(px.shape[:-1] + (3,), px.dtype)], axis=-1)
    if not np.issubdtype(px.dtype, np.floating):
        raise ValueError(f"pixels must be linear floating-point values, got dtype {px.dtype} "
                         "(convert integer images with studio.core.images.read_texture)")
    if noise <= 0:
        raise ValueError("noise must be positive (pixel units)")
    shape = px.shape[:-1]
    flat = px.reshape(-1, 6)
    if flat.dtype not in (np.float32, np.float64) or not flat.flags.c_contiguous:
        flat = np.ascontiguousarray(flat, dtype=np.float32)
    n = flat.shape[0]

    if kmode == IK.MODE_TEMPORAL:
        ref_u, ref_v = _reference_coordinates(reference, model, shape)
    st = _start_table(model, kmode)
    lut = _lut32(model)
    sat = np.inf if saturation is None else float(saturation)
    out = np.empty((IK.N_OUT, n), dtype=np.float32)
    status = np.empty(n, dtype=np.uint8)
    t0 = time.perf_counter()
    for start in range(0, n, _BLOCK):
        stop = min(n, start + _BLOCK)
        if kmode == IK.MODE_TEMPORAL:
            IK.invert_temporal(flat[start:stop], lut, ref_u[start:stop], ref_v[start:stop], sat,
                               float(noise), model.melanin_max, model.hemoglobin_max,
                               out, status, start)
        else:
            IK.invert_texels(flat[start:stop], lut, kmode, st.cand, st.mean, st.axes, st.q_lo, st.q_inv_step, sat, int(iterations),
                             1e-5, float(noise), 2.0 * float(noise), model.melanin_max,
                             model.hemoglobin_max, out, status, start)
        if progress is not None:
            progress(stop / n, f"{mode}: {stop:,}/{n:,} texels")
    seconds = time.perf_counter() - t0

    def r(a):
        return a.reshape(shape)

    return ChromophoreMaps(hemoglobin=r(out[IK.O_HB]), melanin=r(out[IK.O_MEL]), diffuse=r(out[IK.O_WD]),
                           specular=r(out[IK.O_WS]), residual=r(out[IK.O_RES]),
                           uncertainty=r(out[IK.O_SIG_HB]), melanin_uncertainty=r(out[IK.O_SIG_MEL]),
                           status=r(status), mode=mode, noise=float(noise), model_name=model.name,
                           seconds=seconds, coordinates=(r(out[IK.O_U]), r(out[IK.O_V])))
