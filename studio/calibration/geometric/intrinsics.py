"""One camera's intrinsics from ChArUco views: K, the distortion model chosen on held-out views,
outlier views rejected with reasons, parameter 1σ.

Method (Zhang 2000, "A flexible new technique for camera calibration", IEEE TPAMI 22:1330, as
OpenCV implements it in ``calibrateCameraExtended``; model selection by cross-validation as
mrcal's documentation argues for, https://mrcal.secretsauce.net/tour-cross-validation.html):

1. **Initial guess** from the views' homographies (``initCameraMatrix2D``) and every fit started
   from it with ``CALIB_USE_INTRINSIC_GUESS``: OpenCV 5's Schur-complement solver can settle in a
   poor minimum from its own start (environment notes).
2. **Outlier views**: a fit with the k1k2p1p2 model; a view whose reprojection RMS exceeds
   ``max(3 × median, median + 5 σ_MAD, 0.5 px)`` is rejected with that reason (a mis-detected
   corner or a blurred flash), as are views with fewer than :data:`~detect.MIN_CORNERS` corners
   or corners on one line (no homography); then the fit is repeated without them (twice at most).
3. **Distortion model** (:data:`MODELS`, fewest terms first): each is fitted on all but one
   contiguous block of views (``folds`` blocks; contiguous in time, so a held-out view is not a
   near-copy of a training one) and scored on the block held out — the view's pose solved with
   the fitted intrinsics (``solvePnP``), its corners' reprojection error pooled (px RMS). The
   simplest model within one standard error of the best held-out score wins
   (:func:`choose_model`: the one-standard-error rule on paired per-view differences): a free k3
   lowers the training RMS and moves the image edges (issue 9 §2); it is kept only when it
   predicts views it did not see better.
4. **Final fit** of the chosen model on every view kept; 1σ of each parameter from OpenCV's
   ``stdDeviationsIntrinsics`` (px for fx, fy, cx, cy; unitless for k1…).

Units: pixels; board points in mm (the board's own unit: any unit works for intrinsics).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import cv2
import numpy as np

from studio.calibration.errors import CalibrationInputError
from studio.calibration.geometric.detect import MIN_CORNERS, BoardDetection, detect_corners, _detector

__all__ = ["MODELS", "IntrinsicsResult", "TooFewViews", "calibrate_camera", "calibrate_detections",
           "reprojection_rms", "choose_model", "outlier_limit", "MIN_VIEWS", "HELDOUT_TOLERANCE"]

_ZERO_T = cv2.CALIB_ZERO_TANGENT_DIST
#: distortion models, fewest terms first: name → (terms, OpenCV flags fixing the others at 0)
MODELS = {
    "k1": (("k1",), cv2.CALIB_FIX_K2 | cv2.CALIB_FIX_K3 | _ZERO_T),
    "k1k2": (("k1", "k2"), cv2.CALIB_FIX_K3 | _ZERO_T),
    "k1k2p1p2": (("k1", "k2", "p1", "p2"), cv2.CALIB_FIX_K3),
    "k1k2p1p2k3": (("k1", "k2", "p1", "p2", "k3"), 0),
}
#: OpenCV's order of stdDeviationsIntrinsics (the first nine)
_SIGMA_NAMES = ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3")
#: views one camera needs: each of the pose's 6 unknowns per view comes with ≥ 16 corner
#: coordinates, and 4 intrinsics + distortion need several board orientations (Zhang 2000 §3:
#: ≥ 3 in general position; twice that so that a held-out block can be left out)
MIN_VIEWS = 6
#: a richer model is not chosen for a held-out RMS gain below this fraction (see choose_model)
HELDOUT_TOLERANCE = 0.002
#: a view's reprojection RMS below this (px) is never an outlier: a good corner detection's error
OUTLIER_FLOOR_PX = 0.5
_CRITERIA = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 200, 1e-12)


class TooFewViews(CalibrationInputError):
    """A camera has too few usable board views."""


@dataclass
class IntrinsicsResult:
    """One camera's intrinsics.

    ``K`` (3, 3) px; ``dist`` (5,) OpenCV order k1 k2 p1 p2 k3 (terms outside ``model`` are 0);
    ``rms`` reprojection RMS (px) of the views used; ``per_view`` view name → RMS px (views used);
    ``heldout`` model → held-out RMS px; ``heldout_px`` the chosen model's; ``sigma`` 1σ by name
    (fx, fy, cx, cy px; k1… unitless; fixed terms left out); ``rejected`` view name → reason;
    ``size`` (width, height) px; ``rvecs``/``tvecs`` board → camera per used view (mm);
    ``detections`` the views used, in order.
    """

    K: np.ndarray
    dist: np.ndarray
    rms: float
    per_view: dict[str, float]
    model: str
    heldout: dict[str, float]
    sigma: dict[str, float]
    rejected: dict[str, str]
    size: tuple[int, int]
    rvecs: list[np.ndarray] = field(default_factory=list)
    tvecs: list[np.ndarray] = field(default_factory=list)
    detections: list[BoardDetection] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    @property
    def heldout_px(self) -> float:
        return float(self.heldout.get(self.model, np.nan))

    @property
    def views_used(self) -> list[str]:
        return list(self.per_view)

    @property
    def model_dist(self) -> np.ndarray:
        """The distortion stored for the model: 4 terms (k1 k2 p1 p2) unless k3 is free."""
        return self.dist[:5] if "k3" in MODELS[self.model][0] else self.dist[:4]


def _fit(dets: Sequence[BoardDetection], size: tuple[int, int], model: str, K0: np.ndarray):
    obj = [d.object_points.astype(np.float32) for d in dets]
    img = [d.image_points.astype(np.float32).reshape(-1, 1, 2) for d in dets]
    flags = MODELS[model][1] | cv2.CALIB_USE_INTRINSIC_GUESS
    rms, K, dist, rvecs, tvecs, std_i, _std_e, per_view = cv2.calibrateCameraExtended(
        obj, img, size, K0.copy(), np.zeros(5), flags=flags, criteria=_CRITERIA)
    return float(rms), K, np.asarray(dist, dtype=np.float64).ravel()[:5], rvecs, tvecs, \
        np.asarray(std_i).ravel(), np.asarray(per_view).ravel()


def _initial_K(dets: Sequence[BoardDetection], size: tuple[int, int]) -> np.ndarray:
    obj = [d.object_points.astype(np.float32) for d in dets]
    img = [d.image_points.astype(np.float32).reshape(-1, 1, 2) for d in dets]
    return cv2.initCameraMatrix2D(obj, img, size, 1.0)


def reprojection_rms(det: BoardDetection, K: np.ndarray, dist: np.ndarray) -> float:
    """RMS (px) of ``det``'s corners reprojected after solving its pose with fixed K, dist."""
    ok, rvec, tvec = cv2.solvePnP(det.object_points, det.image_points, K, dist, flags=cv2.SOLVEPNP_IPPE)
    if not ok:
        return float("inf")
    rvec, tvec = cv2.solvePnPRefineLM(det.object_points, det.image_points, K, dist, rvec, tvec)
    proj, _ = cv2.projectPoints(det.object_points, rvec, tvec, K, dist)
    return float(np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - det.image_points) ** 2, axis=1))))


def outlier_limit(per_view_rms) -> tuple[float, float]:
    """(limit, median) px: a view whose reprojection RMS exceeds ``max(3 × median, median + 5 σ_MAD,
    0.5 px)`` is an outlier (module docstring, step 2) — the calibration's rule and the review's."""
    per_view = np.asarray(per_view_rms, dtype=np.float64)
    med = float(np.median(per_view))
    mad = 1.4826 * float(np.median(np.abs(per_view - med)))
    return max(3.0 * med, med + 5.0 * mad, OUTLIER_FLOOR_PX), med


def _degenerate(d: BoardDetection) -> bool:
    c = d.object_points[:, :2] - d.object_points[:, :2].mean(axis=0)
    s = np.linalg.svd(c, compute_uv=False)
    return s.size < 2 or s[1] < 0.1 * s[0]


def _split(n: int, folds: int) -> list[np.ndarray]:
    return [b for b in np.array_split(np.arange(n), folds) if b.size]


def choose_model(per_view_sq: dict[str, np.ndarray], models: list[str]) -> str:
    """The simplest model whose held-out error is within one standard error of the best one's
    (the one-standard-error rule, Hastie, Tibshirani & Friedman 2009, *The Elements of Statistical
    Learning* §7.10), the standard error taken of the **paired** per-view differences (every model
    is scored on the same held-out views, so view-to-view variation cancels) — and never less
    than :data:`HELDOUT_TOLERANCE` of the best (a gain below it moves no corner measurably).
    ``per_view_sq``: model → (V,) each view's held-out sum of squared errors (px²)."""
    best = min(models, key=lambda m: per_view_sq[m].sum())
    total = {m: per_view_sq[m].sum() for m in models}
    for m in models:
        d = per_view_sq[m] - per_view_sq[best]
        se = float(np.std(d, ddof=1) * np.sqrt(len(d))) if len(d) > 1 else 0.0   # SE of the sum
        if total[m] - total[best] <= max(se, 2 * HELDOUT_TOLERANCE * total[best]) or m == best:
            return m
    return best


def calibrate_detections(detections: Sequence[BoardDetection], size: tuple[int, int], *, camera: str = "",
                         where: str = "", models: Sequence[str] = tuple(MODELS), folds: int = 4) -> IntrinsicsResult:
    """Intrinsics from detected views (module docstring). ``camera``/``where`` name the camera and
    its recordings in errors. :class:`TooFewViews` when fewer than :data:`MIN_VIEWS` views are usable."""
    who = f"camera {camera}" if camera else "the camera"
    rejected: dict[str, str] = {}
    views: list[BoardDetection] = []
    for i, d in enumerate(detections):
        name = d.view or f"view{i}"
        d.view = name
        if d.n == 0:
            continue   # no board in the frame (it left the view): not a rejection
        if not d.ok:
            rejected[name] = f"too few corners ({d.n} < {MIN_CORNERS})"
        elif _degenerate(d):
            rejected[name] = "corners on one line (no homography)"
        else:
            views.append(d)

    def too_few(n: int) -> TooFewViews:
        seen = "never saw the board" if not any(d.n for d in detections) else f"has {n} usable board views"
        return TooFewViews(f"{who} {seen}{' in ' + where if where else ''} (needs ≥ {MIN_VIEWS}): re-film the "
                           "board sweep with the board filling more of this camera's view, at several tilts")

    if len(views) < MIN_VIEWS:
        raise too_few(len(views))
    K0 = _initial_K(views, size)
    for _ in range(2):   # outlier views: fit, reject, refit
        _, K, _, _, _, _, per_view = _fit(views, size, "k1k2p1p2", K0)
        limit, med = outlier_limit(per_view)
        bad = [i for i, e in enumerate(per_view) if e > limit]
        if not bad:
            break
        for i in bad:
            rejected[views[i].view] = f"reprojection RMS {per_view[i]:.2f} px > {limit:.2f} px " \
                                      f"(3× the median view's {med:.2f} px)"
        views = [v for i, v in enumerate(views) if i not in set(bad)]
        K0 = K
        if len(views) < MIN_VIEWS:
            raise too_few(len(views))
    blocks = _split(len(views), min(folds, len(views) // 2))
    heldout: dict[str, float] = {}
    per_view_sq: dict[str, np.ndarray] = {}   # model → each view's held-out sum of squared errors (px²)
    for model in models:
        sq = np.zeros(len(views))
        for block in blocks:
            train = [v for i, v in enumerate(views) if i not in set(block)]
            _, K, dist, *_ = _fit(train, size, model, K0)
            for i in block:
                e = reprojection_rms(views[i], K, dist)
                sq[i] = e * e * views[i].n
        per_view_sq[model] = sq
        heldout[model] = float(np.sqrt(sq.sum() / sum(v.n for v in views)))
    chosen = choose_model(per_view_sq, list(models))
    rms, K, dist, rvecs, tvecs, std, per_view = _fit(views, size, chosen, K0)
    terms = ("fx", "fy", "cx", "cy") + MODELS[chosen][0]
    sigma = {name: float(std[i]) for i, name in enumerate(_SIGMA_NAMES) if name in terms}
    return IntrinsicsResult(K, dist, rms, {v.view: float(e) for v, e in zip(views, per_view)}, chosen, heldout,
                            sigma, rejected, (int(size[0]), int(size[1])), list(rvecs), list(tvecs), views)


def calibrate_camera(images: Sequence[np.ndarray], board: cv2.aruco.CharucoBoard, *,
                     names: Sequence[str] | None = None, camera: str = "",
                     models: Sequence[str] = tuple(MODELS), folds: int = 4) -> IntrinsicsResult:
    """Intrinsics of one camera from its board images (issue 9 §4).

    ``images``: uint8 grey or BGR arrays (or float linear images), all of one size; ``board`` a
    :class:`cv2.aruco.CharucoBoard` (any size and dictionary); ``names`` per image (default
    ``view<i>``). Returns an :class:`IntrinsicsResult` (``.K``, ``.dist``, ``.rms``, ``.per_view``…).
    """
    images = list(images)
    if not images:
        raise TooFewViews(f"camera {camera or '?'}: no images given")
    h, w = np.asarray(images[0]).shape[:2]
    det = _detector(board)
    dets = [detect_corners(im, board, view=(names[i] if names else f"view{i}"),
                           where=f"camera {camera}" if camera else "", detector=det)
            for i, im in enumerate(images)]
    return calibrate_detections(dets, (w, h), camera=camera, models=models, folds=folds)
