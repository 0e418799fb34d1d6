"""The six-primary camera-pair model: RGB + filtered RGB of skin, and their lookup surfaces.

A stereo pair sees each surface point with a clear camera (RGB) and a camera behind a colour
filter (RfGfBf) (thesis §3.4). With spectral responses S_c (33,) per channel c (the filtered ones
already include the filter) and the light's spectral power L (33,):

**Pixel convention.** Pixels are linear and white-balanced: channel c of a pixel is

    I_c = w_d · Σλ R(λ) S_c(λ) L(λ) / Σλ S_c(λ) L(λ) + w_s

so a perfect white diffuser (R = 1, w_d = 1, w_s = 0) reads 1 in every channel, and the specular
term of the dichromatic model under neutral interface reflection (Shafer 1985; thesis §3.3,
I = w_d·S_d·E + w_s·E) adds w_s to every channel. The light-colour vector of the specular term is
therefore ``light_vector`` = (1, …, 1) in this convention; ``light_raw`` holds Σ S_c·L.

The lookup surfaces (thesis Fig. 3.5) tabulate the diffuse part LUT_c(Cm, Ch) over a grid of
melanin and hemoglobin on a cube law, Cm = Cm_max·u³, Ch = Ch_max·v³ with u, v ∈ [0, 1]
(Jimenez et al. 2010, §4: Cm ∈ (0, 0.5], Ch ∈ (0, 0.32]), so light skin and low blood get most
nodes. The other skin parameters are held at ``[lookup_surfaces]`` of the skin model's resource
file (tuned on real skin spectra in camera space) unless given.
"""

from __future__ import annotations

import json
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from studio.core.skin import PARAM_NAMES, SkinModel, default_model, lookup_surface_params
from studio.core.spectra import N_BANDS, check_spectral

__all__ = ["SixPrimaryModel", "CHANNELS", "MODEL_FORMAT", "NEGATIVE_TOLERANCE"]

CHANNELS = ("R", "G", "B", "Rf", "Gf", "Bf")
MODEL_FORMAT = "studio.camera-pair-model/1"


@dataclass(frozen=True)
class LutAxes:
    """Node coordinates of the lookup surfaces: u, v ∈ [0, 1] and the physical values."""

    u: np.ndarray  # (Nm,) melanin coordinate
    v: np.ndarray  # (Nh,) hemoglobin coordinate
    melanin: np.ndarray  # (Nm,) = melanin_max · u³
    hemoglobin: np.ndarray  # (Nh,) = hemoglobin_max · v³


#: Negative values down to this fraction of a curve's peak are numerical round-off (colour-science's
#: spectral alignment leaves −2e-19 where a measured curve is 0) and are clipped to 0 with a warning;
#: anything more negative is a wrong curve and is refused.
NEGATIVE_TOLERANCE = 1e-6


def _non_negative(curve: np.ndarray, label: str) -> np.ndarray:
    """``curve`` with round-off below zero clipped (and a warning); ValueError for NaN/inf or real
    negatives (below −NEGATIVE_TOLERANCE × the curve's peak)."""
    if not np.all(np.isfinite(curve)):
        raise ValueError(f"{label} must be finite: it has NaN/inf at "
                         f"{np.count_nonzero(~np.isfinite(curve))} value(s); check the measured curve")
    low = float(curve.min())
    if low >= 0.0:
        return curve
    peak = float(np.abs(curve).max())
    if low < -NEGATIVE_TOLERANCE * peak:
        raise ValueError(f"{label} must be non-negative: its minimum is {low:.3g} "
                         f"({-low / peak:.2g} of its peak {peak:.3g}); a response or light is never "
                         "negative — check the curve (units, baseline subtraction)")
    warnings.warn(f"{label}: {np.count_nonzero(curve < 0)} value(s) below zero down to {low:.2g} "
                  f"(round-off, within {NEGATIVE_TOLERANCE:g} of the peak) clipped to 0",
                  RuntimeWarning, stacklevel=3)
    return np.clip(curve, 0.0, None)


#: most lookup nodes per axis. The surfaces are built from an (Nm, Nh, 33) float64 reflectance,
#: 264 bytes a node before the skin model's intermediates: 1024² is ≈ 0.28 GB of it, the default
#: 192 × 96 is 5 MB; a model file asking 20000² (issue 14: tried to allocate 27 GiB) is refused
MAX_LUT_NODES = 1024


class SixPrimaryModel:
    """Clear + filtered camera responses and light → six-primary pixels of skin.

    Parameters
    ----------
    clear_response, filtered_response : (33, 3) RGB spectral responses on
        :data:`~studio.core.spectra.WAVELENGTHS`; the filtered one includes the filter.
    illuminant : (33,) relative spectral power of the light.
    skin : the :class:`SkinModel` (default: the shared default model).
    lut_size : nodes (melanin, hemoglobin) of the lookup surfaces.
    melanin_max, hemoglobin_max : top of the cube-law ranges (volume fractions).
    skin_params : values for the skin parameters other than melanin and hemoglobin used by the
        lookup surfaces and by :meth:`render` (default: :func:`~studio.core.skin.lookup_surface_params`;
        given values override those).
    name : free text shown in the GUI and written to saved models.
    """

    def __init__(self, clear_response, filtered_response, illuminant, skin: SkinModel | None = None,
                 *, lut_size: tuple[int, int] = (192, 96), melanin_max: float = 0.5,
                 hemoglobin_max: float = 0.32, skin_params: dict[str, float] | None = None,
                 name: str = ""):
        clear = check_spectral(clear_response, "clear_response", axis=0)
        filtered = check_spectral(filtered_response, "filtered_response", axis=0)
        light = check_spectral(illuminant, "illuminant")
        for label, r in (("clear_response", clear), ("filtered_response", filtered)):
            if r.shape != (N_BANDS, 3):
                raise ValueError(f"{label} must be (33, 3) (bands × RGB), got {r.shape}")
        if light.shape != (N_BANDS,):
            raise ValueError(f"illuminant must be (33,), got {light.shape}")
        self.clear_response = _non_negative(clear, "clear_response")
        self.filtered_response = _non_negative(filtered, "filtered_response")
        self.illuminant = _non_negative(light, "illuminant")
        self.skin = skin or default_model()
        self.skin_params = {**lookup_surface_params(), **{k: float(v) for k, v in (skin_params or {}).items()}}
        bad = set(self.skin_params) - (set(PARAM_NAMES) - {"melanin", "hemoglobin"})
        if bad:
            raise TypeError(f"skin_params may not set {sorted(bad)}")
        self.name = name
        responses = np.concatenate([self.clear_response, self.filtered_response], axis=1)  # (33, 6)
        weighted = responses * self.illuminant[:, None]
        self.light_raw = weighted.sum(axis=0)  # (6,) Σ S_c L
        if np.any(self.light_raw <= 0):
            raise ValueError("a channel sees no light (response × illuminant sums to 0)")
        #: (33, 6) maps a band reflectance to white-balanced diffuse pixel values
        self.projection = weighted / self.light_raw[None, :]
        self.light_vector = np.ones(6)
        self.melanin_max = float(melanin_max)
        self.hemoglobin_max = float(hemoglobin_max)
        try:
            size = tuple(int(n) for n in lut_size)
        except (TypeError, ValueError):
            raise ValueError(f"lut_size must be two integers (melanin, hemoglobin nodes), got {lut_size!r}") from None
        if len(size) != 2 or not all(2 <= n <= MAX_LUT_NODES for n in size):
            raise ValueError(f"lut_size must be two node counts in 2..{MAX_LUT_NODES}, got {lut_size!r} "
                             f"(the default {(192, 96)} is within 2e-5 of the exact model)")
        self.lut_size = size
        self._lut: np.ndarray | None = None
        self._axes: LutAxes | None = None

    # -- rendering ---------------------------------------------------------------------------
    def project(self, reflectance) -> np.ndarray:
        """Diffuse white-balanced pixel values (..., 6) of band reflectance (..., 33)."""
        return check_spectral(reflectance, "reflectance") @ self.projection

    def render(self, melanin, hemoglobin, diffuse=1.0, specular=0.0, **other_params) -> np.ndarray:
        """Six-primary pixels (..., 6) of skin: diffuse·project(R(melanin, hemoglobin)) + specular.

        Exact (evaluates the skin model, not the lookup surfaces). All arguments broadcast.
        ``other_params`` override this model's skin parameters.
        """
        params = {**self.skin_params, **other_params}
        refl = self.skin.reflectance(melanin, hemoglobin, **params)
        d = np.asarray(diffuse, dtype=float)[..., None]
        s = np.asarray(specular, dtype=float)[..., None]
        return d * self.project(refl) + s * self.light_vector

    def render_lut(self, melanin, hemoglobin, diffuse=1.0, specular=0.0) -> np.ndarray:
        """Like :meth:`render` but through the lookup surfaces (bilinear): ~100x faster, within
        ~2e-5 of the exact model for these surfaces' defaults. float32 (..., 6)."""
        from scipy.ndimage import map_coordinates

        mel = np.asarray(melanin, dtype=float)
        hb = np.asarray(hemoglobin, dtype=float)
        shape = np.broadcast_shapes(mel.shape, hb.shape)
        u = np.broadcast_to(self.u_from_melanin(mel) * (self.lut_size[0] - 1), shape).ravel()
        v = np.broadcast_to(self.v_from_hemoglobin(hb) * (self.lut_size[1] - 1), shape).ravel()
        coords = np.stack([u, v])
        lut = self.lut
        px = np.stack([map_coordinates(lut[..., c], coords, order=1, mode="nearest") for c in range(6)],
                      axis=-1).reshape(shape + (6,))
        d = np.asarray(diffuse, dtype=float)[..., None]
        s = np.asarray(specular, dtype=float)[..., None]
        return (d * px + s).astype(np.float32)

    # -- lookup surfaces ---------------------------------------------------------------------
    @property
    def axes(self) -> LutAxes:
        if self._axes is None:
            u = np.linspace(0.0, 1.0, self.lut_size[0])
            v = np.linspace(0.0, 1.0, self.lut_size[1])
            self._axes = LutAxes(u, v, self.melanin_max * u ** 3, self.hemoglobin_max * v ** 3)
        return self._axes

    @property
    def lut(self) -> np.ndarray:
        """Diffuse six-primary lookup surfaces (Nm, Nh, 6) over :attr:`axes` (built on first use)."""
        if self._lut is None:
            ax = self.axes
            refl = self.skin.reflectance(ax.melanin[:, None], ax.hemoglobin[None, :], **self.skin_params)
            self._lut = np.ascontiguousarray(self.project(refl))
        return self._lut

    def melanin_from_u(self, u):
        return self.melanin_max * np.asarray(u) ** 3

    def hemoglobin_from_v(self, v):
        return self.hemoglobin_max * np.asarray(v) ** 3

    def u_from_melanin(self, melanin):
        return np.cbrt(np.clip(np.asarray(melanin, float) / self.melanin_max, 0.0, 1.0))

    def v_from_hemoglobin(self, hemoglobin):
        return np.cbrt(np.clip(np.asarray(hemoglobin, float) / self.hemoglobin_max, 0.0, 1.0))

    # -- persistence -------------------------------------------------------------------------
    def to_dict(self) -> dict:
        return {"format": MODEL_FORMAT, "name": self.name,
                "wavelengths_nm": [400 + 10 * i for i in range(N_BANDS)],
                "clear_response": self.clear_response.tolist(),
                "filtered_response": self.filtered_response.tolist(),
                "illuminant": self.illuminant.tolist(),
                "skin_params": self.skin_params, "lut_size": list(self.lut_size),
                "melanin_max": self.melanin_max, "hemoglobin_max": self.hemoglobin_max}

    def save(self, path: str | Path) -> None:
        """Write the model as JSON (atomically: temp file, then rename)."""
        path = Path(path)
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text(json.dumps(self.to_dict(), indent=1))
        tmp.replace(path)

    @classmethod
    def from_dict(cls, data: dict, source: str = "model") -> "SixPrimaryModel":
        if not isinstance(data, dict) or data.get("format") != MODEL_FORMAT:
            raise ValueError(f"{source}: not a camera-pair model (expected format {MODEL_FORMAT!r})")
        wl = data.get("wavelengths_nm")
        if wl != [400 + 10 * i for i in range(N_BANDS)]:
            raise ValueError(f"{source}: responses must be on 400-720 nm in 10 nm steps")
        try:
            return cls(np.array(data["clear_response"], float), np.array(data["filtered_response"], float),
                       np.array(data["illuminant"], float), skin_params=data.get("skin_params") or {},
                       lut_size=tuple(data.get("lut_size", (192, 96))),
                       melanin_max=float(data.get("melanin_max", 0.5)),
                       hemoglobin_max=float(data.get("hemoglobin_max", 0.32)), name=data.get("name", ""))
        except KeyError as exc:
            raise ValueError(f"{source}: missing field {exc}") from None

    @classmethod
    def load(cls, path: str | Path) -> "SixPrimaryModel":
        """Read a model written by :meth:`save` (JSON; never pickle)."""
        path = Path(path)
        try:
            data = json.loads(path.read_text())
        except json.JSONDecodeError as exc:
            raise ValueError(f"{path}: not valid JSON ({exc})") from None
        return cls.from_dict(data, str(path))

    @classmethod
    def from_library(cls, camera: str | None = None, filter: str | None = None,
                     illuminant: str | None = None, **kwargs) -> "SixPrimaryModel":
        """A model from the spectral library: one measured camera for both sides, a filter, a light."""
        from studio.core import library as lib

        camera = camera or lib.DEFAULT_CAMERA
        filter_name, transmittance = lib.load_filter(filter or lib.DEFAULT_FILTER)
        light_name = illuminant or lib.DEFAULT_ILLUMINANT
        clear = lib.camera_response(camera)
        kwargs.setdefault("name", f"{camera} + {filter_name} under {light_name}")
        return cls(clear, clear * transmittance[:, None], lib.illuminant(light_name), **kwargs)
