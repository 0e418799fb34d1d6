"""The supervisor's verdict on the geometric calibration and the strobe sync: one rule set for
the review panel, its report and the CLI.

Each check is a measured value against an editable (pass ≤, warn ≤) pair, graded by the one
badge rule of the radiometric review (:func:`studio.calibration.result.badge`: above ``warn``
fails, NaN fails) and combined by its :func:`studio.calibration.review.overall` (the worst).
Defaults are the issue's targets (issue 9 §2: reprojection ≤ 0.15 px, vertical disparity ≤ 0.1 px,
triangulated board ≤ 0.05 mm; §1: frame-start error ≤ 50 µs median, ≤ 200 µs worst) and mrcal's
advice (more than 3 % outliers should raise questions; a cross-validation difference should lie
within the uncertainties).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from studio.calibration.result import badge
from studio.calibration.review import overall

__all__ = ["GEO_CHECKS", "GeometryThresholds", "Verdict", "camera_verdict", "pair_verdict", "sync_verdict"]

#: check key → (title, unit shown, display scale, which subject it judges)
GEO_CHECKS = {
    "rms_px": ("Reprojection RMS", " px", 1.0, "camera"),
    "outlier_view_share": ("Outlier views (share of used views)", " %", 100.0, "camera"),
    "empty_cells": ("Image cells with no corner", " %", 100.0, "camera"),
    "uncertainty_max_px": ("Projection uncertainty, worst covered cell (1σ)", " px", 1.0, "camera"),
    "cv_ratio_p95": ("Cross-validation difference / its 1σ, p95 of covered cells", "×", 1.0, "camera"),
    "dy_rms_px": ("Rectified vertical disparity RMS", " px", 1.0, "pair"),
    "triangulation_rms_mm": ("Triangulated board error RMS", " mm", 1.0, "pair"),
    "edge_rms_us": ("Strobe edge residual RMS", " µs", 1.0, "sync"),
    "missed_share": ("Flashes of the rig log not found", " %", 100.0, "sync"),
}


@dataclass(frozen=True)
class GeometryThresholds:
    """(pass ≤, warn ≤) per check of :data:`GEO_CHECKS`, in stored units (px, share, mm, µs).

    ``cv_ratio_p95``: |difference| over √(σ_a² + σ_b²) is Rayleigh-like (p95 ≈ 2.45) when the two
    halves agree within their uncertainty; 3 passes, 5 warns. ``empty_cells``: 30 % of the image
    without corners leaves the lens model extrapolated in the corners (mrcal's "insufficient data").
    """

    rms_px: tuple[float, float] = (0.15, 0.30)
    outlier_view_share: tuple[float, float] = (0.03, 0.10)
    empty_cells: tuple[float, float] = (0.30, 0.50)
    uncertainty_max_px: tuple[float, float] = (0.10, 0.30)
    cv_ratio_p95: tuple[float, float] = (3.0, 5.0)
    dy_rms_px: tuple[float, float] = (0.10, 0.30)
    triangulation_rms_mm: tuple[float, float] = (0.05, 0.25)
    edge_rms_us: tuple[float, float] = (50.0, 200.0)
    missed_share: tuple[float, float] = (0.0, 0.05)

    def to_dict(self) -> dict[str, Any]:
        return {k: list(v) for k, v in asdict(self).items()}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "GeometryThresholds":
        """Known keys only; ``ValueError`` on a pair that is not two numbers with pass ≤ warn."""
        out = {}
        for k, v in d.items():
            if k not in cls.__dataclass_fields__:
                continue
            try:
                a, b = (float(x) for x in v)
            except (TypeError, ValueError):
                raise ValueError(f"threshold {k!r}: expected [pass, warn], got {v!r}") from None
            if not (np.isfinite(a) and np.isfinite(b)) or a > b:
                raise ValueError(f"threshold {k!r}: pass {a} must be ≤ warn {b}")
            out[k] = (a, b)
        return cls(**out)

    def grade(self, values: dict[str, float]) -> dict[str, str]:
        return {k: badge(v, *getattr(self, k)) for k, v in values.items() if k in GEO_CHECKS}


@dataclass
class Verdict:
    """A subject's (camera, pair, or a camera's sync) values, badges and overall badge."""

    subject: str
    values: dict[str, float]
    badges: dict[str, str]
    overall: str

    def text(self, key: str) -> str:
        if key not in self.values:
            return "—"
        _, unit, scale, _ = GEO_CHECKS[key]
        v = self.values[key]
        return f"{v * scale:.3g}{unit}" if np.isfinite(v) else "—"


def _verdict(subject: str, values: dict[str, float], thresholds: GeometryThresholds) -> Verdict:
    badges = thresholds.grade(values)
    return Verdict(subject, values, badges, overall(badges))


def camera_verdict(diag, thresholds: GeometryThresholds) -> Verdict:
    """Badges of a :class:`~.diagnostics.CameraDiagnostics`."""
    # uncertainty and cross-validation are judged where corners were seen: outside, the model is
    # extrapolated, which the coverage check judges (the maps show every cell)
    covered = diag.coverage > 0
    unc = diag.uncertainty[covered & np.isfinite(diag.uncertainty)]
    ratio = diag.cv_ratio[covered & np.isfinite(diag.cv_ratio)]
    values = {"rms_px": diag.rms, "outlier_view_share": diag.outlier_share, "empty_cells": 1.0 - diag.coverage_share,
              "uncertainty_max_px": float(unc.max()) if unc.size else float("nan"),
              "cv_ratio_p95": float(np.percentile(ratio, 95)) if ratio.size else float("nan")}
    return _verdict(diag.camera, values, thresholds)


def pair_verdict(pair, thresholds: GeometryThresholds) -> Verdict:
    """Badges of a :class:`~.diagnostics.PairDiagnostics`."""
    return _verdict(pair.name, {"dy_rms_px": pair.dy_rms, "triangulation_rms_mm": pair.triangulation_rms_mm},
                    thresholds)


def sync_verdict(subject: str, edge_rms_us: float, missed_share: float, synced: bool,
                 thresholds: GeometryThresholds) -> Verdict:
    """Badges of a camera's sync in one recording; a camera that is not synced fails outright."""
    v = _verdict(subject, {"edge_rms_us": edge_rms_us, "missed_share": missed_share}, thresholds)
    if not synced:
        v.badges["synced"] = "fail"
        v.overall = "fail"
    return v
