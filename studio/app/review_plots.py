"""The calibration review's plot data, computed off the GUI thread (Qt-free).

The review panel's plots (tone curve and its samples, residual histograms and QQ plot) need a
few numpy passes over a calibration: decoding the fitted tone curve at 256 codes, the nominal
BT.709 curve, normalised residuals, their histograms, 164 normal quantiles. Computed here, in
the engine step that read or re-solved the calibration (:mod:`studio.app.review_steps`), so the
widgets only hand the arrays to their existing plot items (``setData``), which is what keeps a
camera switch under the GUI heartbeat's 50 ms. The threshold-dependent part (the ΔE / relative
error histogram against the pass and outlier lines) is :func:`grade_histogram`: cheap, and
recomputed on the GUI thread as the supervisor edits thresholds.

Shapes: ``C`` = 3 channels (R, G, B), ``n`` = used patches. Code values and linear values are
fractions of full scale (0..1); residuals in % of full scale or in σ as named.
"""

from __future__ import annotations

from dataclasses import dataclass
from statistics import NormalDist

import numpy as np

from studio.calibration.result import CameraCalibration, Thresholds

__all__ = ["ToneArrays", "ResidualArrays", "GradeHistogram", "PatchCells", "CameraPlots", "camera_plots",
           "tone_arrays", "residual_arrays", "grade_histogram", "patch_cells", "normalised_residuals",
           "normal_quantiles"]

#: histogram of normalised residuals: −4σ … 4σ in 32 bins (values beyond go to the end bins)
Z_EDGES = np.linspace(-4.0, 4.0, 33)
#: bins of the ΔE / relative-error histogram
GRADE_BINS = 30


@dataclass(frozen=True)
class ToneArrays:
    """The tone plot: ``code`` (256,), ``nominal`` (256,) BT.709 decode, ``fitted`` (256, C) the
    calibration's curves, ``models`` their names; samples ``sample_code``/``sample_linear``
    (n, C) and their ``residual_pct`` (n, C) in % of full scale; ``rms`` (fraction)."""

    code: np.ndarray
    nominal: np.ndarray
    fitted: np.ndarray
    models: tuple[str, ...]
    sample_code: np.ndarray
    sample_linear: np.ndarray
    residual_pct: np.ndarray
    rms: float


@dataclass(frozen=True)
class ResidualArrays:
    """The residual diagnostics of the used patches: ``z`` (n, C) residuals / σ; histogram
    ``z_counts`` (C, 32) over :data:`Z_EDGES`; the Gaussian it should follow (``gauss_x``,
    ``gauss_y``, counts per bin); the QQ plot (``quantiles`` (n,) against ``z_sorted`` (n, C));
    ``bias`` and ``sigma`` (C,) in linear value."""

    z: np.ndarray
    z_counts: np.ndarray
    gauss_x: np.ndarray
    gauss_y: np.ndarray
    quantiles: np.ndarray
    z_sorted: np.ndarray
    bias: np.ndarray
    sigma: np.ndarray

    @property
    def qq_limit(self) -> float:
        return float(max(3.0, np.abs(self.quantiles).max())) if self.quantiles.size else 3.0


@dataclass(frozen=True)
class GradeHistogram:
    """Fitted and held-out grade of the used patches (ΔE₀₀ on clear cameras, relative error on
    filtered ones, in the grade's display unit): ``edges`` (31,), ``counts`` name → (30,),
    ``medians`` name → value, the ``pass_at`` / ``outlier_at`` lines, the grade's ``name`` and
    ``unit``, and how many patches were used."""

    edges: np.ndarray
    counts: dict[str, np.ndarray]
    medians: dict[str, float]
    pass_at: float
    outlier_at: float
    name: str
    unit: str
    used: int


@dataclass(frozen=True)
class PatchCells:
    """The patch table's cells that do not depend on thresholds or exclusions being edited: per
    column, the (J,) texts and the (J,) numeric or string sort keys (NaN sorts below every value:
    −inf), and the held-out relative error (J,) of each used patch's worst channel (NaN if left
    out)."""

    text: dict[str, list[str]]
    sort: dict[str, np.ndarray]
    rel: np.ndarray


@dataclass(frozen=True)
class CameraPlots:
    """Everything threshold-independent the review plots draw for one calibration."""

    camera: str
    tone: ToneArrays
    residuals: ResidualArrays | None      # None: no used patches
    patches: PatchCells | None = None


def normalised_residuals(cal: CameraCalibration) -> np.ndarray:
    """(n_used, 3) residuals of the used patches divided by each channel's standard deviation."""
    r = cal.patches.residual[cal.patches.used]
    sigma = r.std(axis=0)
    return r / np.where(sigma > 0, sigma, 1.0)


def tone_arrays(cal: CameraCalibration) -> ToneArrays:
    from studio.core.transfer import tone_curve

    tone = cal.tone_curve()
    code = np.linspace(0.0, 1.0, 256)
    fitted = tone.decode(np.repeat(code[:, None], 3, axis=1))
    s_code = np.asarray(cal.tone_samples.get("code", []), float).reshape(-1, 3)
    s_lin = np.asarray(cal.tone_samples.get("linear", []), float).reshape(-1, 3)
    res = (s_lin - tone.decode(s_code)) * 100 if s_code.size else np.empty((0, 3))
    fallback = float(np.sqrt(np.mean(res ** 2)) / 100) if res.size else float("nan")
    return ToneArrays(code, tone_curve("bt709").decode(code), fitted, tuple(ch.model for ch in tone.channels),
                      s_code, s_lin, res, float(cal.stats.get("tone_rms", fallback)))


def residual_arrays(cal: CameraCalibration) -> ResidualArrays | None:
    p = cal.patches
    used = p.used
    if not used.any():
        return None
    z = normalised_residuals(cal)
    counts = np.stack([np.histogram(np.clip(z[:, c], -4, 4), Z_EDGES)[0] for c in range(3)])
    x = np.linspace(-4.0, 4.0, 200)
    width = Z_EDGES[1] - Z_EDGES[0]
    n = len(z)
    # normal quantiles from the standard library: scipy.stats imported for them held the GUI
    # thread ≈ 0.7 s the first time a camera was shown
    q = normal_quantiles(n)
    return ResidualArrays(z, counts, x, n * width * np.exp(-x ** 2 / 2) / np.sqrt(2 * np.pi), q,
                          np.sort(z, axis=0), p.residual[used].mean(axis=0), p.residual[used].std(axis=0))


def normal_quantiles(n: int) -> np.ndarray:
    """(n,) standard normal quantiles at (k − ½)/n: the QQ plot's x axis (also the geometry review's)."""
    return np.array([NormalDist().inv_cdf(k) for k in (np.arange(1, n + 1) - 0.5) / max(n, 1)])


def _fmt(x: float, spec: str = ".2f") -> str:
    return format(x, spec) if np.isfinite(x) else "—"


def _rgb(v: np.ndarray, digits: int = 4) -> str:
    return "  ".join(f"{x:.{digits}f}" for x in v)


def _key(x: np.ndarray) -> np.ndarray:
    """Numeric sort keys: patches left out (NaN) sort below every measured one."""
    x = np.asarray(x, float)
    return np.where(np.isfinite(x), x, -np.inf)


def patch_cells(cal: CameraCalibration) -> PatchCells:
    """Texts and sort keys of the patch table's fixed columns (the Use and Flag columns follow
    the supervisor's edits and are made by the table)."""
    from studio.calibration.result import relative_error

    p = cal.patches
    used = p.used
    rel = np.where(used, relative_error(p.observed, p.heldout).max(axis=1), np.nan)
    text = {"Chart": list(p.chart), "Patch": list(p.name), "Code RGB": [_rgb(v, 3) for v in p.code],
            "Observed RGB": [_rgb(v) for v in p.observed], "Predicted RGB": [_rgb(v) for v in p.predicted],
            "Residual RGB": [_rgb(v) for v in p.residual], "ΔE₀₀": [_fmt(v) for v in p.delta_e],
            "Held-out ΔE₀₀": [_fmt(v) for v in p.heldout_delta_e], "Held-out rel. err": [_fmt(v, ".1%") for v in rel]}
    sort = {"Chart": np.asarray(p.chart, str), "Patch": np.asarray(p.name, str),
            **{k: np.linalg.norm(getattr(p, a), axis=1) for k, a in
               (("Code RGB", "code"), ("Observed RGB", "observed"), ("Predicted RGB", "predicted"),
                ("Residual RGB", "residual"))},
            "ΔE₀₀": _key(p.delta_e), "Held-out ΔE₀₀": _key(p.heldout_delta_e), "Held-out rel. err": _key(rel)}
    return PatchCells(text, sort, rel)


def camera_plots(cal: CameraCalibration) -> CameraPlots:
    """The threshold-independent plot and table data of ``cal`` (engine side: a few ms of numpy)."""
    return CameraPlots(cal.camera, tone_arrays(cal), residual_arrays(cal), patch_cells(cal))


def grade_histogram(cal: CameraCalibration, thresholds: Thresholds) -> GradeHistogram | None:
    """The held-out grade histogram against ``thresholds`` (None: no used patches)."""
    from studio.calibration.review import patch_grade

    used = cal.patches.used
    if not used.any():
        return None
    grade = patch_grade(cal, thresholds)   # ΔE on clear cameras, relative error on filtered ones
    fitted, held = grade.fitted[used] * grade.scale, grade.values[used] * grade.scale
    top = max(grade.fail_at * grade.scale * 1.2, float(np.nanmax(held)) * 1.05)
    edges = np.linspace(0.0, top, GRADE_BINS + 1)
    counts = {name: np.histogram(np.clip(v, 0, top), edges)[0] for name, v in (("fitted", fitted), ("held-out", held))}
    medians = {"fitted": float(np.median(fitted)), "held-out": float(np.median(held))}
    return GradeHistogram(edges, counts, medians, grade.pass_max * grade.scale, grade.fail_at * grade.scale,
                          grade.name, grade.unit, int(used.sum()))
