"""The supervisor's verdict on a camera's calibration: one rule set for the CLI, the GUI and the report.

:func:`camera_checks` grades a :class:`~studio.calibration.result.CameraCalibration` against
:class:`~studio.calibration.result.Thresholds`: the stored statistics (held-out ΔE2000 only on
clear cameras — a filtered camera is not colourimetric —, held-out relative error, tone RMS,
response uncertainty) and the share of used patches beyond the outlier limits
(:meth:`Thresholds.outliers`, recomputed so that an edited outlier threshold shows at once); the
overall badge is the worst of them, ``none`` when nothing was judged.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from studio.calibration.result import CameraCalibration, Thresholds, badge

__all__ = ["CHECKS", "BADGES", "CameraChecks", "camera_checks", "outlier_indices", "overall", "judged_by_de",
           "PatchGrade", "patch_grade"]

#: check key → (title, unit shown, display scale, short column title)
CHECKS = {"heldout_median_de": ("Held-out ΔE₀₀ median (clear cameras)", "", 1.0, "ΔE₀₀\nmedian"),
          "heldout_p95_de": ("Held-out ΔE₀₀ p95 (clear cameras)", "", 1.0, "ΔE₀₀\np95"),
          "heldout_rel_median": ("Held-out relative error, median", "%", 100.0, "rel.\nmedian"),
          "heldout_rel_p95": ("Held-out relative error, p95", "%", 100.0, "rel.\np95"),
          "tone_rms": ("Tone RMS", "%", 100.0, "tone\nRMS"),
          "response_uncertainty": ("Response σ (RMS σ/peak where it sees)", "%", 100.0, "resp.\nσ"),
          "outlier_share": ("Outliers (share of used patches)", "%", 100.0, "outliers")}
#: badges from best to worst; ``none``: not judged
BADGES = ("pass", "warn", "fail")


def overall(badges) -> str:
    """The worst of some badges (an iterable or a dict's values); ``none`` when there are none."""
    values = badges.values() if isinstance(badges, dict) else badges
    present = [b for b in values if b in BADGES]
    return max(present, key=BADGES.index) if present else "none"


def judged_by_de(cal: CameraCalibration) -> bool:
    """Whether ΔE2000 judges this camera (clear cameras only: see :class:`Thresholds`)."""
    return bool(cal.stats.get("colourimetric", 1.0))


@dataclass
class CameraChecks:
    camera: str
    values: dict[str, float]    # check → value (stored units)
    badges: dict[str, str]      # check → pass / warn / fail
    overall: str                # worst badge, "none" if nothing was judged
    outliers: list[int]         # patch indices beyond the outlier limits (used patches only)

    def text(self, key: str) -> str:
        """The check's value as shown to the supervisor (bracketed when not judged)."""
        if key not in self.values:
            return "—"
        _, unit, scale, _ = CHECKS[key]
        s = f"{self.values[key] * scale:.2f}{unit}"
        return s if key in self.badges else f"({s})"


def outlier_indices(cal: CameraCalibration, thresholds: Thresholds) -> list[int]:
    """Used patches beyond the outlier limits (the pipeline's rule, :meth:`Thresholds.outliers`)."""
    return [int(i) for i in np.flatnonzero(thresholds.outliers(cal.patches, judged_by_de(cal)))]


def camera_checks(cal: CameraCalibration, thresholds: Thresholds) -> CameraChecks:
    """Badges of ``cal`` against ``thresholds``; values of unjudged checks (ΔE of a filtered
    camera) are kept for display, without a badge."""
    badges = thresholds.checks(cal.stats)
    values = {k: float(cal.stats[k]) for k in Thresholds.CHECKS if k in cal.stats}
    outliers = outlier_indices(cal, thresholds)
    used = int(cal.patches.used.sum())
    share = len(outliers) / used if used else float("nan")
    values["outlier_share"] = share
    badges["outlier_share"] = badge(share, *thresholds.outlier_share)
    return CameraChecks(cal.camera, values, badges, overall(badges), outliers)


@dataclass(frozen=True)
class PatchGrade:
    """How a camera's patches are graded on the chart, the histogram and the patch table: by
    held-out ΔE2000 on a clear camera, by held-out relative error (worst channel) on a filtered
    one — the metric its verdict uses. ``values`` (J,); ``pass_max`` green, ``fail_at`` red."""

    name: str             # "ΔE₀₀" or "rel. err"
    values: np.ndarray    # held out
    fitted: np.ndarray    # the same from the fit that saw the patch
    pass_max: float
    fail_at: float
    scale: float          # display scale (100 for %)
    unit: str

    def text(self, i: int) -> str:
        v = float(self.values[i])
        return "—" if not np.isfinite(v) else f"{v * self.scale:.1f}{self.unit}"


def patch_grade(cal: CameraCalibration, thresholds: Thresholds) -> PatchGrade:
    """The grading metric of ``cal``'s patches (see :class:`PatchGrade`)."""
    from studio.calibration.result import relative_error

    p = cal.patches
    if judged_by_de(cal):
        return PatchGrade("ΔE₀₀", np.asarray(p.heldout_delta_e, float), np.asarray(p.delta_e, float),
                          thresholds.heldout_median_de[0], thresholds.outlier_de, 1.0, "")
    return PatchGrade("rel. err", relative_error(p.observed, p.heldout).max(axis=1),
                      relative_error(p.observed, p.predicted).max(axis=1), thresholds.heldout_rel_median[0],
                      thresholds.outlier_rel, 100.0, "%")
