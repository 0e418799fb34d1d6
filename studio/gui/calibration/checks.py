"""What the supervisor's badges say about one calibration (shared by the camera list and the report).

The four stored checks come from :meth:`Thresholds.checks`; the panel adds the share of used
patches whose held-out ΔE is beyond ``thresholds.outlier_de`` (recomputed here, so editing the
outlier threshold shows at once, before any re-solve) and an overall badge, the worst of them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from studio.calibration.result import CameraCalibration, Thresholds, badge
from studio.gui.calibration.style import OUTLIER_SHARE, worst

#: check key → (title, unit shown, display scale, short column title for the camera list)
CHECKS = {"heldout_median_de": ("Held-out ΔE₀₀ median", "", 1.0, "ΔE₀₀\nmedian"),
          "heldout_p95_de": ("Held-out ΔE₀₀ p95", "", 1.0, "ΔE₀₀\np95"),
          "tone_rms": ("Tone RMS", "%", 100.0, "tone\nRMS"),
          "response_uncertainty": ("Response σ (median σ/peak)", "%", 100.0, "resp.\nσ"),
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
    p = cal.patches
    over = np.nan_to_num(p.heldout_delta_e, nan=np.inf) > thresholds.outlier_de
    return [int(i) for i in np.flatnonzero(p.used & over)]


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
