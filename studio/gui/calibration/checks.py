"""What the supervisor's badges say about one calibration (shared by the camera list and the report).

The stored checks come from :meth:`Thresholds.checks` (ΔE only on clear cameras); the panel adds
the share of used patches beyond the outlier limits (:meth:`Thresholds.outliers`, (recomputed here, so editing the
outlier threshold shows at once, before any re-solve) and an overall badge, the worst of them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from studio.calibration.result import CameraCalibration, Thresholds, badge
from studio.gui.calibration.style import OUTLIER_SHARE, worst

#: check key → (title, unit shown, display scale, short column title for the camera list)
CHECKS = {"heldout_median_de": ("Held-out ΔE₀₀ median (clear cameras)", "", 1.0, "ΔE₀₀\nmedian"),
          "heldout_p95_de": ("Held-out ΔE₀₀ p95 (clear cameras)", "", 1.0, "ΔE₀₀\np95"),
          "heldout_rel_median": ("Held-out relative error, median", "%", 100.0, "rel.\nmedian"),
          "heldout_rel_p95": ("Held-out relative error, p95", "%", 100.0, "rel.\np95"),
          "tone_rms": ("Tone RMS", "%", 100.0, "tone\nRMS"),
          "response_uncertainty": ("Response σ (RMS σ/peak where it sees)", "%", 100.0, "resp.\nσ"),
          "outlier_share": ("Outliers", "%", 100.0, "outliers")}


@dataclass
class CameraChecks:
    camera: str
    values: dict[str, float]    # check → value (stored units)
    badges: dict[str, str]      # check → pass / warn / fail
    overall: str
    outliers: list[int]         # patch indices beyond the outlier threshold (used patches only)

    def text(self, key: str) -> str:
        """The check's value as shown to the supervisor."""
        if key not in self.values:
            return "—"
        _, unit, scale, _ = CHECKS[key]
        return f"{self.values[key] * scale:.2f}{unit}"


def outlier_indices(cal: CameraCalibration, thresholds: Thresholds) -> list[int]:
    """Used patches beyond the outlier limits (the pipeline's rule, :meth:`Thresholds.outliers`)."""
    colourimetric = bool(cal.stats.get("colourimetric", 1.0))
    return [int(i) for i in np.flatnonzero(thresholds.outliers(cal.patches, colourimetric))]


def camera_checks(cal: CameraCalibration, thresholds: Thresholds) -> CameraChecks:
    """Badges of ``cal`` against ``thresholds``."""
    values = {k: float(cal.stats[k]) for k in thresholds.checks(cal.stats)}
    badges = thresholds.checks(cal.stats)
    outliers = outlier_indices(cal, thresholds)
    used = int(cal.patches.used.sum())
    share = len(outliers) / used if used else float("nan")
    values["outlier_share"] = share
    badges["outlier_share"] = badge(share, *OUTLIER_SHARE)
    return CameraChecks(cal.camera, values, badges, worst(badges.values()), outliers)
