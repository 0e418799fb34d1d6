"""Bio-optical skin reflectance: a two-layer Kubelka-Munk model and its fit to measured spectra.

Skin is an epidermis (melanin, thickness d) over a semi-infinite dermis (blood), after Donner &
Jensen 2006 ("A spectral BSSRDF for shading human skin", EGSR) as used by Jimenez et al. 2010
("A practical appearance model for dynamic facial color", SIGGRAPH Asia), with Kubelka-Munk light
transport (see :mod:`studio.core.km_kernel` for the equations and their sources).

Absorption (mm⁻¹) at wavelength λ:

* epidermis: μa,e = Cm·[βm·μa,eu + (1−βm)·μa,pheo] + (1−Cm)·μa,base
* dermis:    μa,d = Ch·[γ·μa,HbO2 + (1−γ)·μa,Hb] + (1−Ch)·μa,base

with melanin and baseline absorption from Jacques (``resources/skin/melanin_jacques.csv``,
``baseline_jacques.csv``) and blood absorption from Prahl's molar extinction
(``hemoglobin_prahl.csv``) at 150 g/L, 64,500 g/mol. Reduced scattering follows Jacques 2013's skin
fit, scaled (``scattering``), with its Mie exponent free (``mie_power``) and a dermis/epidermis
ratio (``dermis_scattering``). ``surface`` adds a wavelength-flat reflectance: the specular part
that contact spectrophotometers include ("SCI" geometry); it is 0 for what cameras call diffuse.

The model is evaluated on :data:`~studio.core.spectra.FINE_WAVELENGTHS` and band-averaged onto the
33-band grid, like the instruments whose spectra it is fitted to. Constants, defaults, bounds and
priors live in ``resources/skin/skin_model.toml`` with their sources.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from typing import Callable, Mapping

import numpy as np

from studio.core import km_kernel as K
from studio.core.spectra import (FINE_WAVELENGTHS, N_BANDS, WAVELENGTHS, band_matrix,
                                 check_spectral, read_spectral_csv)
from studio.resources import resource_path

__all__ = ["PARAM_NAMES", "ParameterSpec", "SkinModel", "SkinFit", "fit_reflectance",
           "default_model", "lookup_surface_params"]

#: Order of the model's parameters (kernel vector order). Units in :attr:`SkinModel.parameters`.
PARAM_NAMES = ("melanin", "melanin_blend", "hemoglobin", "oxygenation", "epidermis_thickness",
               "scattering", "mie_power", "dermis_scattering", "surface")


@dataclass(frozen=True)
class ParameterSpec:
    """One model parameter: unit, default, fit bounds, fit transform and prior."""

    name: str
    unit: str
    default: float
    bounds: tuple[float, float]
    log: bool
    prior_mean: float
    prior_sd: float
    free: bool

    def to_u(self, value: float) -> float:
        """The fit's unbounded coordinate of a physical value (logit of the position in bounds)."""
        lo, hi = self.bounds
        if self.log:
            t = (math.log(value) - math.log(lo)) / (math.log(hi) - math.log(lo))
        else:
            t = (value - lo) / (hi - lo)
        t = min(max(t, 1e-9), 1 - 1e-9)
        return math.log(t / (1 - t))

    def position(self, values: np.ndarray) -> np.ndarray:
        """Position in [0, 1] of physical values within the bounds, in the fit's scale."""
        lo, hi = self.bounds
        v = np.asarray(values, dtype=float)
        if self.log:
            return (np.log(v) - math.log(lo)) / (math.log(hi) - math.log(lo))
        return (v - lo) / (hi - lo)


def _load_config() -> dict:
    with open(resource_path("skin", "skin_model.toml"), "rb") as fh:
        return tomllib.load(fh)


class SkinModel:
    """Two-layer skin reflectance, vectorised over arrays of parameters.

    Parameters broadcast against each other; the result gains a last axis of 33 bands
    (:data:`~studio.core.spectra.WAVELENGTHS`). Omitted parameters take their defaults
    (``model.defaults``), which may be overridden per model: ``SkinModel(oxygenation=0.8)``.
    """

    def __init__(self, **defaults: float):
        cfg = _load_config()
        self.parameters: dict[str, ParameterSpec] = {}
        for name in PARAM_NAMES:
            p = cfg["parameters"][name]
            self.parameters[name] = ParameterSpec(
                name, p["unit"], float(p["default"]), (float(p["bounds"][0]), float(p["bounds"][1])),
                bool(p["log"]), float(p["prior_mean"]), float(p["prior_sd"]), bool(p["free"]))
        unknown = set(defaults) - set(PARAM_NAMES)
        if unknown:
            raise TypeError(f"unknown skin parameter(s) {sorted(unknown)}; known: {PARAM_NAMES}")
        self.defaults = {n: float(defaults.get(n, self.parameters[n].default)) for n in PARAM_NAMES}
        self.fine_wavelengths = FINE_WAVELENGTHS
        self.tables = self._build_tables(cfg)
        bm = band_matrix(FINE_WAVELENGTHS, WAVELENGTHS)
        width = int((bm > 0).sum(axis=1).max())
        self._band_idx = np.zeros((N_BANDS, width), dtype=np.int64)
        self._band_w = np.zeros((N_BANDS, width))
        for j in range(N_BANDS):
            nz = np.flatnonzero(bm[j])
            self._band_idx[j, : nz.size] = nz
            self._band_w[j, : nz.size] = bm[j, nz]

    # -- spectral tables ---------------------------------------------------------------------
    @staticmethod
    def _build_tables(cfg: dict) -> np.ndarray:
        fw = FINE_WAVELENGTHS
        wl_hb, hb, _ = read_spectral_csv(resource_path("skin", "hemoglobin_prahl.csv"))
        wl_mel, mel, _ = read_spectral_csv(resource_path("skin", "melanin_jacques.csv"))
        wl_base, base, _ = read_spectral_csv(resource_path("skin", "baseline_jacques.csv"))
        blood = cfg["blood"]
        # decadic molar extinction (cm^-1/M) -> mm^-1 of whole blood
        to_mm = math.log(10.0) * blood["concentration_g_per_L"] / blood["molar_mass_g_per_mol"] / 10.0
        sc = cfg["scattering"]
        x = fw / sc["reference_wavelength_nm"]
        t = np.zeros((K.N_TABLES, fw.size))
        t[K.T_EU] = np.interp(fw, wl_mel, mel["eumelanin_mm-1"])
        t[K.T_PHEO] = np.interp(fw, wl_mel, mel["pheomelanin_mm-1"])
        t[K.T_BASE] = np.interp(fw, wl_base, base["baseline_mm-1"])
        t[K.T_OXY] = np.interp(fw, wl_hb, hb["oxy_cm-1_per_M"]) * to_mm
        t[K.T_DEOXY] = np.interp(fw, wl_hb, hb["deoxy_cm-1_per_M"]) * to_mm
        t[K.T_RAY] = sc["reference_mm-1"] * sc["rayleigh_fraction"] * x ** -4.0
        t[K.T_MIE] = sc["reference_mm-1"] * (1.0 - sc["rayleigh_fraction"])
        t[K.T_X] = x
        return np.ascontiguousarray(t)

    def absorption(self, **params: float) -> dict[str, np.ndarray]:
        """Epidermis and dermis absorption and reduced scattering (mm⁻¹) on the fine grid."""
        p = self._param_matrix(params)[0]
        t = self.tables
        mua_e = p[0] * (p[1] * t[K.T_EU] + (1 - p[1]) * t[K.T_PHEO]) + (1 - p[0]) * t[K.T_BASE]
        mua_d = p[2] * (p[3] * t[K.T_OXY] + (1 - p[3]) * t[K.T_DEOXY]) + (1 - p[2]) * t[K.T_BASE]
        mus_e = p[5] * (t[K.T_RAY] + t[K.T_MIE] * t[K.T_X] ** -p[6])
        return {"wavelength_nm": FINE_WAVELENGTHS, "epidermis_mua": mua_e, "dermis_mua": mua_d,
                "epidermis_musp": mus_e, "dermis_musp": p[7] * mus_e}

    # -- evaluation --------------------------------------------------------------------------
    def _param_matrix(self, params: Mapping[str, object]) -> tuple[np.ndarray, tuple[int, ...]]:
        unknown = set(params) - set(PARAM_NAMES)
        if unknown:
            raise TypeError(f"unknown skin parameter(s) {sorted(unknown)}; known: {PARAM_NAMES}")
        arrays = [np.asarray(params.get(n, self.defaults[n]), dtype=float) for n in PARAM_NAMES]
        shape = np.broadcast_shapes(*(a.shape for a in arrays))
        mat = np.empty((int(np.prod(shape)), len(PARAM_NAMES)))
        for i, a in enumerate(arrays):
            mat[:, i] = np.broadcast_to(a, shape).ravel()
        bad = ~np.isfinite(mat)
        if bad.any():
            raise ValueError(f"non-finite skin parameter(s): {sorted({PARAM_NAMES[i] for i in np.nonzero(bad)[1]})}")
        return mat, shape

    def reflectance(self, melanin=None, hemoglobin=None, **other_params) -> np.ndarray:
        """Band reflectance (..., 33) in [0, 1] on :data:`WAVELENGTHS`.

        ``melanin`` (volume fraction), ``hemoglobin`` (blood volume fraction) and any other
        parameter of :data:`PARAM_NAMES` as scalars or arrays that broadcast together.
        """
        params = dict(other_params)
        if melanin is not None:
            params["melanin"] = melanin
        if hemoglobin is not None:
            params["hemoglobin"] = hemoglobin
        mat, shape = self._param_matrix(params)
        out = K.reflectance_bands(mat, self.tables, self._band_idx, self._band_w)
        return out.reshape(shape + (N_BANDS,))

    def reflectance_and_jacobian(self, **params) -> tuple[np.ndarray, np.ndarray]:
        """Band reflectance (..., 33) and its derivative (..., 33, 9) wrt :data:`PARAM_NAMES`."""
        mat, shape = self._param_matrix(params)
        r, j = K.reflectance_bands_jac(mat, self.tables, self._band_idx, self._band_w)
        return r.reshape(shape + (N_BANDS,)), j.reshape(shape + (N_BANDS, len(PARAM_NAMES)))


_DEFAULT: SkinModel | None = None


def lookup_surface_params() -> dict[str, float]:
    """The skin parameters six-primary lookup surfaces hold fixed (``[lookup_surfaces]`` in
    ``resources/skin/skin_model.toml``: tuned on real skin in camera space, see there)."""
    table = _load_config().get("lookup_surfaces", {})
    unknown = set(table) - set(PARAM_NAMES)
    if unknown:
        raise ValueError(f"skin_model.toml [lookup_surfaces]: unknown parameter(s) {sorted(unknown)}")
    return {k: float(v) for k, v in table.items()}


def default_model() -> SkinModel:
    """A shared :class:`SkinModel` with the resource defaults (built once; it is immutable)."""
    global _DEFAULT
    if _DEFAULT is None:
        _DEFAULT = SkinModel()
    return _DEFAULT


# -- fitting ---------------------------------------------------------------------------------
@dataclass
class SkinFit:
    """Result of :func:`fit_reflectance` for N spectra.

    ``params[name]`` (N,) for every parameter (fixed ones repeated); attributes for the main ones.
    ``rmse`` (N,) reflectance RMS residual over the bands used; ``fitted`` (N, 33) model spectra;
    ``at_bound`` (N,) True where a free parameter ended within 1 % (of its fit scale) of a bound;
    ``valid`` (N,) False for spectra that were rejected (non-finite, out of [0, 1.5]).
    """

    params: dict[str, np.ndarray]
    rmse: np.ndarray
    fitted: np.ndarray
    at_bound: np.ndarray
    at_bound_by_param: dict[str, np.ndarray]
    valid: np.ndarray
    iterations: np.ndarray
    free: tuple[str, ...]
    seconds: float = 0.0
    notes: list[str] = field(default_factory=list)

    def __getattr__(self, name: str) -> np.ndarray:
        params = self.__dict__.get("params")
        if params is not None and name in params:
            return params[name]
        raise AttributeError(name)

    @property
    def melanin(self) -> np.ndarray:
        return self.params["melanin"]

    @property
    def hemoglobin(self) -> np.ndarray:
        return self.params["hemoglobin"]

    def summary(self) -> dict[str, float]:
        """Median/p90 RMSE, fraction at a bound and spectra per second."""
        ok = self.valid
        r = self.rmse[ok]
        return {"n": int(ok.sum()), "median_rmse": float(np.median(r)) if r.size else float("nan"),
                "p90_rmse": float(np.percentile(r, 90)) if r.size else float("nan"),
                "fraction_at_bound": float(self.at_bound[ok].mean()) if r.size else float("nan"),
                "spectra_per_second": float(ok.sum() / self.seconds) if self.seconds else float("nan")}


def fit_reflectance(spectra, model: SkinModel | None = None, *, free: tuple[str, ...] | None = None,
                    fixed: Mapping[str, float] | None = None, weights=None, sigma: float = 0.005,
                    iterations: int = 20, progress: Callable[[float, str], None] | None = None,
                    chunk: int = 2048) -> SkinFit:
    """Fit the skin model to measured reflectance spectra (N, 33), all at once.

    A maximum-a-posteriori Levenberg-Marquardt fit per spectrum (compiled, parallel): data term
    Σ((R_model − R)/sigma)² with ``sigma`` the reflectance noise scale, plus a broad Gaussian prior
    per free parameter in its bounded-logit coordinate (``resources/skin/skin_model.toml``). The
    prior is what makes the over-complete model identifiable: without it melanin blend,
    scattering and surface trade off and pile up at their bounds (science notes §2).

    ``free``: parameters to fit (default: those marked free in the resource file; epidermis
    thickness is held because only melanin × thickness is identifiable). ``fixed``: values of the
    others (default: model defaults). ``weights`` (N, 33) or (33,) per-band weights (0 = ignore a
    band). ``progress(fraction, message)`` is called between chunks and may raise to cancel.
    """
    import time

    model = model or default_model()
    y = check_spectral(spectra, "spectra")
    if y.ndim == 1:
        y = y[None]
    if y.ndim != 2:
        raise ValueError(f"spectra must be (N, 33), got shape {y.shape}")
    n = y.shape[0]
    w = np.ones_like(y) if weights is None else np.broadcast_to(np.asarray(weights, float), y.shape).copy()
    valid = np.all(np.isfinite(y), axis=1) & np.all((y >= -0.01) & (y <= 1.5), axis=1)
    valid &= (w > 0).sum(axis=1) >= 10
    y_clean = np.where(np.isfinite(y), y, 0.0)
    specs = model.parameters
    free = tuple(free) if free is not None else tuple(n_ for n_ in PARAM_NAMES if specs[n_].free)
    unknown = set(free) - set(PARAM_NAMES)
    if unknown:
        raise ValueError(f"unknown parameter(s) to fit: {sorted(unknown)}")
    p_fixed = np.array([float((fixed or {}).get(n_, model.defaults[n_])) for n_ in PARAM_NAMES])
    fidx = np.array([PARAM_NAMES.index(n_) for n_ in free], dtype=np.int64)
    lo = np.array([specs[n_].bounds[0] for n_ in free])
    hi = np.array([specs[n_].bounds[1] for n_ in free])
    logs = np.array([specs[n_].log for n_ in free])
    u0 = np.array([specs[n_].to_u(specs[n_].prior_mean) for n_ in free])
    psd = np.array([specs[n_].prior_sd for n_ in free])

    out_p = np.full((n, len(PARAM_NAMES)), np.nan)
    out_u = np.zeros((n, len(free)))
    rmse = np.full(n, np.nan)
    iters = np.zeros(n, dtype=np.int64)
    t0 = time.perf_counter()
    rows = np.flatnonzero(valid)
    for start in range(0, rows.size, chunk):
        sel = rows[start:start + chunk]
        u, p, r, it = K.fit_batch(np.ascontiguousarray(y_clean[sel]), np.ascontiguousarray(w[sel]),
                                  p_fixed, fidx, lo, hi, logs, u0, psd, float(sigma), int(iterations),
                                  model.tables, model._band_idx, model._band_w)
        out_u[sel], out_p[sel], rmse[sel], iters[sel] = u, p, r, it
        if progress is not None:
            progress(min(1.0, (start + sel.size) / max(rows.size, 1)), f"fitted {start + sel.size}/{rows.size} spectra")
    seconds = time.perf_counter() - t0
    params = {name: out_p[:, i] for i, name in enumerate(PARAM_NAMES)}
    fitted = np.full_like(y, np.nan)
    if rows.size:
        fitted[rows] = K.reflectance_bands(np.ascontiguousarray(out_p[rows]), model.tables,
                                           model._band_idx, model._band_w)
    by_param = {}
    at_bound = np.zeros(n, dtype=bool)
    for name in free:
        pos = specs[name].position(np.where(valid, params[name], specs[name].default))
        b = valid & ((pos < 0.01) | (pos > 0.99))
        by_param[name] = b
        at_bound |= b
    notes = []
    if (~valid).any():
        notes.append(f"{int((~valid).sum())} spectra rejected (non-finite or outside [0, 1.5])")
    return SkinFit(params, rmse, fitted, at_bound, by_param, valid, iters, free, seconds, notes)
