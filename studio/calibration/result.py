"""A camera's radiometric calibration as the studio stores it, and the supervisor's thresholds.

One :class:`CameraCalibration` per camera is written by the calibration pipeline
(:mod:`studio.calibration.pipeline`), stored in the session as JSON (:mod:`studio.calibration.store`;
never pickle) and shown by the calibration review panel. It holds everything a supervisor needs to
judge it without re-running anything:

- the spectral response ``curves`` (33, 3) on :data:`studio.core.spectra.WAVELENGTHS` (400–720 nm,
  10 nm), in linear white-balanced camera value per unit spectral radiance of the multispectral
  capture's relative scale, with a per-band 1σ ``uncertainty``;
- the tone curve (code value in [0, 1] → linear value per channel, a
  :class:`studio.core.tone_curve.ToneFit` dictionary) with the samples it was fitted to;
- the patch table: for every chart patch its code value, linear observed value, the model's
  prediction (fitted and held-out), residuals, ΔE2000 and a flag; excluded patches stay in the
  table (flag ``excluded``) so the supervisor can bring them back;
- chart detections (corners per chart, ``mcc`` or ``manual``), summary statistics, the baselines'
  statistics, provenance (inputs, versions, parameters) and the supervisor's review decision.

Patch flags: ``ok`` (used), ``saturated`` / ``dark`` / ``outside`` (left out by the measurement:
clipped, too dark to trust, or partly outside the image), ``excluded``
(left out by the supervisor), ``outlier`` (used, but its residual is beyond the threshold).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

__all__ = ["CameraCalibration", "PatchTable", "Review", "Thresholds", "badge", "SCHEMA",
           "PATCH_FLAGS", "relative_error", "REL_FLOOR"]

#: Format tag of the stored JSON; bump ``version`` on an incompatible change.
SCHEMA = {"format": "six-primary-studio/radiometric-calibration", "version": 1}
PATCH_FLAGS = ("ok", "saturated", "dark", "outside", "excluded", "outlier")


#: The relative error's floor (linear value, white = 1): below it values are compared in absolute
#: terms — dark patches have a few code values of signal, where relative error means nothing.
REL_FLOOR = 0.05


def relative_error(observed, predicted) -> np.ndarray:
    """(J, 3) |observed − predicted| / max(observed, REL_FLOOR) (linear values, white = 1)."""
    observed = np.asarray(observed, dtype=float)
    return np.abs(observed - np.asarray(predicted, dtype=float)) / np.maximum(observed, REL_FLOOR)


def _arr(x, shape_tail: tuple[int, ...] = (), dtype=float) -> np.ndarray:
    a = np.asarray(x, dtype=dtype)
    if shape_tail and a.shape[1:] != shape_tail:
        raise ValueError(f"expected shape (*, {', '.join(map(str, shape_tail))}), got {a.shape}")
    return a


@dataclass
class PatchTable:
    """Per-patch values of one camera's calibration; J patches over all charts.

    chart, name, flag : (J,) str
    code : (J, 3) mean code value in [0, 1] (gamma-encoded, as recorded)
    observed : (J, 3) linear value (code through the fitted tone curve)
    predicted : (J, 3) linear value the fitted response gives for the patch's radiance
    heldout : (J, 3) the same, from a fit that did not see the patch (cross-validation)
    delta_e : (J,) ΔE2000 between observed and predicted; heldout_delta_e: (J,) the same held out
    radiance : (J, 33) the patch's spectral radiance (multispectral capture, relative units): kept
        so that a re-solve after excluding patches needs no re-measurement
    neutral : (J,) bool, patches of (nearly) flat reflectance, the tone curve's anchors
    """

    chart: list[str]
    name: list[str]
    code: np.ndarray
    observed: np.ndarray
    predicted: np.ndarray
    heldout: np.ndarray
    delta_e: np.ndarray
    heldout_delta_e: np.ndarray
    flag: list[str]
    radiance: np.ndarray
    neutral: np.ndarray

    def __post_init__(self) -> None:
        self.code, self.observed, self.predicted, self.heldout = (
            _arr(a, (3,)) for a in (self.code, self.observed, self.predicted, self.heldout))
        self.delta_e, self.heldout_delta_e = _arr(self.delta_e), _arr(self.heldout_delta_e)
        self.radiance = _arr(self.radiance)
        self.neutral = _arr(self.neutral, dtype=bool)
        self.chart, self.name, self.flag = list(self.chart), list(self.name), list(self.flag)
        n = len(self.chart)
        for key in ("name", "flag", "code", "observed", "predicted", "heldout", "delta_e",
                    "heldout_delta_e", "radiance", "neutral"):
            if len(getattr(self, key)) != n:
                raise ValueError(f"patch table: {key} has {len(getattr(self, key))} rows, chart has {n}")
        bad = sorted(set(self.flag) - set(PATCH_FLAGS))
        if bad:
            raise ValueError(f"patch table: unknown flags {bad}; known: {PATCH_FLAGS}")

    def __len__(self) -> int:
        return len(self.chart)

    @property
    def residual(self) -> np.ndarray:
        """(J, 3) observed − predicted, linear value."""
        return self.observed - self.predicted

    @property
    def used(self) -> np.ndarray:
        """(J,) bool: patches the fit used (``ok`` and ``outlier``)."""
        return np.isin(np.asarray(self.flag), ["ok", "outlier"])

    def key(self, i: int) -> str:
        """A patch's stable identifier, ``chart/name`` (what exclusions are stored as)."""
        return f"{self.chart[i]}/{self.name[i]}"

    def to_dict(self) -> dict[str, Any]:
        return {k: (v.tolist() if isinstance(v, np.ndarray) else list(v)) for k, v in vars(self).items()}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "PatchTable":
        return cls(**{k: d[k] for k in ("chart", "name", "code", "observed", "predicted", "heldout",
                                        "delta_e", "heldout_delta_e", "flag", "radiance", "neutral")})


@dataclass
class Review:
    """The supervisor's decision: ``pending``, ``accepted`` or ``rejected``, by whom, when, why."""

    status: str = "pending"
    reviewer: str = ""
    time: str = ""
    note: str = ""

    def __post_init__(self) -> None:
        if self.status not in ("pending", "accepted", "rejected"):
            raise ValueError(f"review status {self.status!r}: expected pending, accepted or rejected")


@dataclass
class CameraCalibration:
    """One camera's radiometric calibration (see the module docstring for units)."""

    camera: str
    wavelengths: np.ndarray                       # (33,) nm
    curves: np.ndarray                            # (33, 3)
    uncertainty: np.ndarray                       # (33, 3) 1σ
    alpha: float                                  # regularisation weight the fit used
    method: str                                   # estimator name (studio.core.radiometric)
    tone: dict[str, Any]                          # ToneFit.to_dict()
    tone_samples: dict[str, list]                 # {"code": (N,3), "linear": (N,3)} fitted points
    patches: PatchTable
    detections: dict[str, dict[str, Any]]         # chart name → ChartDetection.to_dict()
    stats: dict[str, float] = field(default_factory=dict)
    baselines: dict[str, dict[str, float]] = field(default_factory=dict)
    provenance: dict[str, Any] = field(default_factory=dict)
    review: Review = field(default_factory=Review)
    excluded: list[str] = field(default_factory=list)   # patch keys the supervisor excluded

    def __post_init__(self) -> None:
        self.wavelengths = _arr(self.wavelengths)
        self.curves = _arr(self.curves, (3,))
        self.uncertainty = _arr(self.uncertainty, (3,))
        if self.curves.shape != (len(self.wavelengths), 3) or self.uncertainty.shape != self.curves.shape:
            raise ValueError(f"curves {self.curves.shape} / uncertainty {self.uncertainty.shape} do not "
                             f"match {len(self.wavelengths)} wavelengths")

    def tone_curve(self):
        """The fitted tone curves as a :class:`studio.core.tone_curve.ToneFit` (``decode`` and
        ``encode`` act on (..., 3) arrays, one curve per channel)."""
        from studio.core.tone_curve import ToneFit
        return ToneFit.from_dict(self.tone)

    def to_dict(self) -> dict[str, Any]:
        """JSON-safe dictionary (lists, floats, strings)."""
        return {**SCHEMA, "camera": self.camera, "wavelengths": self.wavelengths.tolist(),
                "curves": self.curves.tolist(), "uncertainty": self.uncertainty.tolist(),
                "alpha": float(self.alpha), "method": self.method, "tone": self.tone,
                "tone_samples": {k: np.asarray(v).tolist() for k, v in self.tone_samples.items()},
                "patches": self.patches.to_dict(), "detections": self.detections,
                "stats": {k: float(v) for k, v in self.stats.items()}, "baselines": self.baselines,
                "provenance": self.provenance, "review": asdict(self.review),
                "excluded": list(self.excluded)}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "CameraCalibration":
        """Inverse of :meth:`to_dict`; a wrong format or version raises ``ValueError``."""
        if d.get("format") != SCHEMA["format"]:
            raise ValueError(f"not a radiometric calibration (format {d.get('format')!r})")
        if d.get("version") != SCHEMA["version"]:
            raise ValueError(f"radiometric calibration version {d.get('version')!r}; this studio reads "
                             f"version {SCHEMA['version']}")
        try:
            return cls(camera=d["camera"], wavelengths=d["wavelengths"], curves=d["curves"],
                       uncertainty=d["uncertainty"], alpha=d["alpha"], method=d["method"],
                       tone=d["tone"], tone_samples=d["tone_samples"],
                       patches=PatchTable.from_dict(d["patches"]), detections=d["detections"],
                       stats=d.get("stats", {}), baselines=d.get("baselines", {}),
                       provenance=d.get("provenance", {}), review=Review(**d.get("review", {})),
                       excluded=list(d.get("excluded", [])))
        except KeyError as e:
            raise ValueError(f"radiometric calibration: missing field {e.args[0]!r}") from None


@dataclass
class Thresholds:
    """Pass/warn limits a supervisor can set; a value above ``warn`` fails.

    ΔE2000 (unitless) of captured vs reconstructed patches held out of the fit; the held-out
    relative error |observed − predicted| / max(observed, 0.05) (fraction, median and 95th
    percentile over patches and channels); tone-curve RMS on the neutral patches in linear value
    (white = 1); response uncertainty, the RMS 1σ over the bands where the channel sees (response
    ≥ 5 % of its peak) as a fraction of the peak, median over channels.

    ΔE is judged on clear cameras only: a filtered camera is not colourimetric (its 3 × 3 map to
    XYZ is ill-conditioned and amplifies noise: even noise-free-truth ΔE floors near 1.1), so
    its fit is judged by the relative error, which means the same for every camera.
    """

    heldout_median_de: tuple[float, float] = (1.0, 2.0)
    heldout_p95_de: tuple[float, float] = (3.0, 5.0)
    heldout_rel_median: tuple[float, float] = (0.02, 0.04)
    heldout_rel_p95: tuple[float, float] = (0.06, 0.10)
    tone_rms: tuple[float, float] = (0.01, 0.02)
    response_uncertainty: tuple[float, float] = (0.05, 0.10)
    outlier_de: float = 5.0   # a used patch of a clear camera above this held-out ΔE is an ``outlier``
    outlier_rel: float = 0.15  # a used patch above this held-out relative error is an ``outlier``
    #: share of used patches flagged as outliers: pass ≤ 3 % (mrcal's advice), warn ≤ 10 %, else fail
    outlier_share: tuple[float, float] = (0.03, 0.10)

    CHECKS = ("heldout_median_de", "heldout_p95_de", "heldout_rel_median", "heldout_rel_p95", "tone_rms",
              "response_uncertainty")
    COLOURIMETRIC = ("heldout_median_de", "heldout_p95_de")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "Thresholds":
        known = {k: (tuple(v) if isinstance(v, list) else v) for k, v in d.items()
                 if k in cls.__dataclass_fields__}
        return cls(**known)

    def checks(self, stats: dict[str, float]) -> dict[str, str]:
        """Badge per check present in ``stats``: ``pass``, ``warn`` or ``fail`` (ΔE checks only
        when ``stats["colourimetric"]`` is true or absent)."""
        colourimetric = bool(stats.get("colourimetric", 1.0))
        return {k: badge(stats[k], *getattr(self, k)) for k in self.CHECKS
                if k in stats and (colourimetric or k not in self.COLOURIMETRIC)}

    def outliers(self, patches: "PatchTable", colourimetric: bool = True) -> np.ndarray:
        """(J,) bool: used patches whose held-out fit is beyond the outlier limits — relative error
        (worst channel) above ``outlier_rel``, or, on a colourimetric (clear) camera, held-out
        ΔE2000 above ``outlier_de``. One rule for the pipeline's flags and the panel's live view."""
        rel = np.nan_to_num(relative_error(patches.observed, patches.heldout).max(axis=1), nan=np.inf)
        over = rel > self.outlier_rel
        if colourimetric:
            over |= np.nan_to_num(patches.heldout_delta_e, nan=np.inf) > self.outlier_de
        return patches.used & over


def badge(value: float, pass_max: float, warn_max: float) -> str:
    """``pass`` if value ≤ pass_max, ``warn`` if ≤ warn_max, else ``fail`` (NaN fails)."""
    if not np.isfinite(value):
        return "fail"
    return "pass" if value <= pass_max else ("warn" if value <= warn_max else "fail")
