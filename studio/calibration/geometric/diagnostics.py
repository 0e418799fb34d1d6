"""What a supervisor needs to judge a geometric calibration: per camera and per stereo pair.

Computed from a camera's stored :class:`~.store.CameraGeometry` and the ChArUco corners of its board
views (:class:`~.detect.BoardDetection`), the diagnostics the best calibration tools show
(``/work/shared/notes/review-diagnostics.md``: mrcal, Kalibr, OpenCV):

- **residuals** of every corner of every used view, the view's board pose solved with the stored
  intrinsics fixed (``solvePnP`` IPPE + LM): the per-camera residual (px, image − model); per view
  its RMS and the outlier rule of the calibration itself (:func:`.intrinsics.outlier_limit`);
- **coverage**: corners counted in a grid of image cells; cells with none are "no data" — the
  regions where the lens model is extrapolated, not fitted (mrcal's regional bins);
- **projection uncertainty** (px, 1σ in the worst direction) of a fixed 3-D point seen at each
  grid pixel, up to the camera's best rotation (:func:`projection_sigma`), propagated from the full covariance of the intrinsics ``s²(JᵀJ)⁻¹`` — the intrinsic
  block of the Schur complement over every view's pose, ``J`` from ``cv2.projectPoints``'
  Jacobian, ``s²`` the residual variance per degree of freedom (mrcal's uncertainty, intrinsics
  only: the rig's pose uncertainty is in the stored σ);
- **cross-validation** (mrcal's most telling check, https://mrcal.secretsauce.net/tour-cross-validation.html):
  the intrinsics solved on two disjoint halves of the views (alternate views, so each half spans
  the sweep), their projection difference per grid pixel (unproject with one half's model to
  0.7 m, best rotation between the two, project with the other's — mrcal's ``projection-diff``)
  against the difference their uncertainties allow (``√(σ_a² + σ_b²)``): a ratio ≫ 1 means the
  model cannot describe the lens, or the data disagree;
- per **pair**: baseline, relative pose, the rectified vertical disparity of the corners both
  cameras saw (Bradley & Heidrich 2010's metric: after ``cv2.stereoRectify`` a corner lies on
  the same row in both images; px) as statistics and a map over the left image, and the board
  triangulated by the pair against the board's geometry (mm, :func:`.extrinsics.pair_check`).

Units: pixels (image coordinates, pixel centres at integers), millimetres in the rig.
Shapes: grids are (rows, cols) = (GRID_ROWS, GRID_COLS) unless named otherwise.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from studio.calibration.geometric.detect import MIN_CORNERS, BoardDetection
from studio.calibration.geometric.intrinsics import MODELS, outlier_limit
from studio.calibration.geometric.store import CameraGeometry

__all__ = ["GRID_COLS", "GRID_ROWS", "CV_DEPTH_MM", "CameraDiagnostics", "PairDiagnostics", "camera_diagnostics",
           "pair_diagnostics", "view_residuals", "intrinsics_covariance", "projection_sigma",
           "projection_difference", "split_halves", "view_key"]

#: the image grid of coverage, uncertainty and cross-validation maps (mrcal's regional bins: 20 × 14)
GRID_COLS, GRID_ROWS = 20, 14
#: depth (mm) at which mrcal-style projection differences unproject: the face's distance in this rig
CV_DEPTH_MM = 700.0
_SIGMA_ORDER = ("k1", "k2", "p1", "p2", "k3")


def _terms(geo: CameraGeometry) -> tuple[str, ...]:
    """The distortion terms the camera's chosen model frees."""
    model = geo.provenance.get("distortion_model")
    if model in MODELS:
        return MODELS[model][0]
    return _SIGMA_ORDER[:geo.dist.size]


def _dist5(d: np.ndarray) -> np.ndarray:
    out = np.zeros(5)
    out[:min(5, d.size)] = d[:5]
    return out


def _pose(det: BoardDetection, K, dist):
    ok, rvec, tvec = cv2.solvePnP(det.object_points, det.image_points, K, dist, flags=cv2.SOLVEPNP_IPPE)
    if not ok:
        return None
    return cv2.solvePnPRefineLM(det.object_points, det.image_points, K, dist, rvec, tvec)


def view_residuals(det: BoardDetection, K: np.ndarray, dist: np.ndarray):
    """(residuals (N, 2) px image − model, rvec, tvec) of a view's pose solved with K, dist fixed;
    None when no pose is found."""
    pose = _pose(det, K, dist)
    if pose is None:
        return None
    rvec, tvec = pose
    proj, _ = cv2.projectPoints(det.object_points, rvec, tvec, K, dist)
    return det.image_points - proj.reshape(-1, 2), rvec, tvec


def intrinsics_covariance(dets: list[BoardDetection], poses: list[tuple[np.ndarray, np.ndarray]], K, dist,
                          terms: tuple[str, ...]) -> tuple[np.ndarray, list[str], float]:
    """Covariance (P, P) of the free intrinsics (fx, fy, cx, cy, then ``terms``), their names, and
    the residual variance s² (px²) — ``s²(JᵀJ)⁻¹`` reduced to the intrinsic block by the Schur
    complement over the views' poses (each view's 6 pose parameters are nuisance)."""
    cols = [6, 7, 8, 9] + [10 + _SIGMA_ORDER.index(t) for t in terms]
    names = ["fx", "fy", "cx", "cy", *terms]
    p = len(cols)
    A = np.zeros((p, p))
    sq, n_res = 0.0, 0
    d5 = _dist5(dist)
    for det, (rvec, tvec) in zip(dets, poses):
        proj, jac = cv2.projectPoints(det.object_points, rvec, tvec, K, d5)
        r = det.image_points - proj.reshape(-1, 2)
        sq += float(np.sum(r ** 2))
        n_res += r.size
        Ji, Jp = jac[:, cols], jac[:, :6]
        C = Jp.T @ Jp
        B = Ji.T @ Jp
        A += Ji.T @ Ji - B @ np.linalg.solve(C + 1e-12 * np.eye(6), B.T)
    dof = max(n_res - p - 6 * len(dets), 1)
    s2 = sq / dof
    return s2 * np.linalg.pinv(A), names, s2


def _grid(size: tuple[int, int], cols: int = GRID_COLS, rows: int = GRID_ROWS) -> np.ndarray:
    """(rows·cols, 2) pixel centres of the grid's cells."""
    w, h = size
    gx = (np.arange(cols) + 0.5) * w / cols - 0.5
    gy = (np.arange(rows) + 0.5) * h / rows - 0.5
    X, Y = np.meshgrid(gx, gy)
    return np.stack([X.ravel(), Y.ravel()], axis=1)


def _rays(px: np.ndarray, K, dist) -> np.ndarray:
    """(N, 3) camera-frame points at :data:`CV_DEPTH_MM` along the rays of pixels (N, 2)."""
    n = cv2.undistortPoints(px.reshape(-1, 1, 2).astype(np.float64), K, dist).reshape(-1, 2)
    return np.c_[n, np.ones(len(n))] * CV_DEPTH_MM


def projection_sigma(size, K, dist, cov: np.ndarray, terms: tuple[str, ...],
                     cols: int = GRID_COLS, rows: int = GRID_ROWS) -> np.ndarray:
    """(rows, cols) px: 1σ, worst direction, of where a fixed point seen at each grid pixel projects,
    after the best rotation of the camera (as in :func:`projection_difference`: a principal point
    shifted with the camera turned to match is the same camera; mrcal compares projections the same
    way). Linearised: the projection's Jacobian to the intrinsics (2M × P) with its part that a
    small rotation explains over the whole grid (least squares on the rotation's Jacobian, 2M × 3)
    removed, then ``J Σ Jᵀ`` per pixel."""
    cidx = [6, 7, 8, 9] + [10 + _SIGMA_ORDER.index(t) for t in terms]
    px = _grid(size, cols, rows)
    P = _rays(px, K, dist)
    _, jac = cv2.projectPoints(P, np.zeros(3), np.zeros(3), K, _dist5(dist))
    W, J = jac[:, :3], jac[:, cidx]
    J = (J - W @ np.linalg.lstsq(W, J, rcond=None)[0]).reshape(-1, 2, len(cidx))
    S = np.einsum("nip,pq,njq->nij", J, cov, J)
    worst = np.linalg.eigvalsh(S)[:, -1]
    return np.sqrt(np.clip(worst, 0, None)).reshape(rows, cols)


def projection_difference(size, K_a, d_a, K_b, d_b, cols: int = GRID_COLS, rows: int = GRID_ROWS) -> np.ndarray:
    """(rows, cols) px: mrcal's projection difference of model b against model a — grid pixels
    unprojected by a to :data:`CV_DEPTH_MM`, rotated by the best rotation between the two (it is
    not a lens property: Kabsch on the rays, then refined on the pixel error), projected by b."""
    from scipy.optimize import least_squares

    px = _grid(size, cols, rows)
    P = _rays(px, K_a, d_a)
    Pb = _rays(px, K_b, d_b)
    a, b = P / np.linalg.norm(P, axis=1, keepdims=True), Pb / np.linalg.norm(Pb, axis=1, keepdims=True)
    U, _, Vt = np.linalg.svd(a.T @ b)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    r0 = cv2.Rodrigues((U @ D @ Vt).T)[0].ravel()

    def res(r):
        q, _ = cv2.projectPoints(P, r, np.zeros(3), K_b, _dist5(d_b))
        return (q.reshape(-1, 2) - px).ravel()

    e = least_squares(res, r0).fun.reshape(-1, 2)
    return np.linalg.norm(e, axis=1).reshape(rows, cols)


def view_key(view: str) -> tuple[str, int]:
    """Sort key of a view name ``recording:flash``: by recording, then flash number (time order)."""
    rec, _, flash = view.rpartition(":")
    return (rec, int(flash)) if flash.isdigit() else (view, -1)


def split_halves(views: list[str]) -> tuple[list[str], list[str]]:
    """Two disjoint halves of a camera's views, alternating in time (each spans the whole sweep)."""
    views = sorted(views, key=view_key)
    return views[0::2], views[1::2]


@dataclass
class CameraDiagnostics:
    """One camera's review figures (module docstring; px unless named).

    ``views`` used view names (in time order, :func:`view_key`), ``view_rms`` (V,) and ``view_outlier`` (V,) bool by the
    calibration's own rule (``outlier_limit_px``); ``excluded`` views the supervisor left out;
    ``points`` (N, 2) and ``residuals`` (N, 2) of every corner of the used views, ``point_view``
    (N,) the view index; ``rms``, ``bias`` (2,) mean and ``sigma`` (2,) per axis; ``coverage`` (rows, cols)
    corner counts; ``cell_rms`` (rows, cols) residual RMS per cell (NaN: fewer than 3 corners);
    ``uncertainty`` (rows, cols) projection 1σ; ``cv_diff`` (rows, cols) cross-validation
    difference and ``cv_ratio`` the same over its allowed 1σ; ``halves`` the two halves' views;
    ``params`` name → (value, σ) from the stored geometry; ``covariance``/``cov_names`` the
    intrinsics' covariance; ``notes`` what could not be computed.
    """

    camera: str
    size: tuple[int, int]
    views: list[str]
    view_rms: np.ndarray
    view_outlier: np.ndarray
    outlier_limit_px: float
    points: np.ndarray
    residuals: np.ndarray
    point_view: np.ndarray
    rms: float
    bias: np.ndarray
    sigma: np.ndarray
    coverage: np.ndarray
    cell_rms: np.ndarray
    uncertainty: np.ndarray
    cv_diff: np.ndarray
    cv_ratio: np.ndarray
    halves: tuple[list[str], list[str]]
    params: dict[str, tuple[float, float]]
    covariance: np.ndarray
    cov_names: list[str]
    excluded: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    @property
    def coverage_share(self) -> float:
        """Share of grid cells holding at least one corner."""
        return float(np.mean(self.coverage > 0))

    @property
    def outlier_share(self) -> float:
        return float(np.mean(self.view_outlier)) if self.view_outlier.size else float("nan")

    @property
    def cv_ratio_p95(self) -> float:
        finite = self.cv_ratio[np.isfinite(self.cv_ratio)]
        return float(np.percentile(finite, 95)) if finite.size else float("nan")

    @property
    def cv_rms(self) -> float:
        finite = self.cv_diff[np.isfinite(self.cv_diff)]
        return float(np.sqrt(np.mean(finite ** 2))) if finite.size else float("nan")


def _fit_half(dets: list[BoardDetection], size, geo: CameraGeometry, terms):
    from studio.calibration.geometric.intrinsics import _fit

    model = geo.provenance.get("distortion_model")
    model = model if model in MODELS else "k1k2p1p2"
    _, K, dist, rvecs, tvecs, _, _ = _fit(dets, size, model, geo.K)
    d = dist[:geo.dist.size]
    cov, _, _ = intrinsics_covariance(dets, list(zip(rvecs, tvecs)), K, d, terms)
    return K, d, cov


def _binned(points: np.ndarray, values: np.ndarray | None, size, cols=GRID_COLS, rows=GRID_ROWS, min_count=3):
    """(counts (rows, cols), RMS of ``values`` per cell with NaN where fewer than ``min_count``)."""
    w, h = size
    ci = np.clip((points[:, 0] + 0.5) * cols / w, 0, cols - 1).astype(int)
    ri = np.clip((points[:, 1] + 0.5) * rows / h, 0, rows - 1).astype(int)
    counts = np.zeros((rows, cols))
    np.add.at(counts, (ri, ci), 1)
    if values is None:
        return counts, None
    sq = np.zeros((rows, cols))
    np.add.at(sq, (ri, ci), values ** 2)
    with np.errstate(invalid="ignore", divide="ignore"):
        rms = np.where(counts >= min_count, np.sqrt(sq / np.maximum(counts, 1)), np.nan)
    return counts, rms


def camera_diagnostics(geo: CameraGeometry, detections: dict[str, BoardDetection],
                       excluded: list[str] | None = None) -> CameraDiagnostics:
    """The review figures of one camera (see :class:`CameraDiagnostics`); ``detections`` view →
    corners (every board view of the camera; only the geometry's used views enter)."""
    notes: list[str] = []
    names = sorted((v for v in geo.views_used if v in detections and detections[v].n >= MIN_CORNERS), key=view_key)
    if len(geo.views_used) > len(names):
        notes.append(f"{len(geo.views_used) - len(names)} used view(s) have no corners in this session's footage")
    K, dist = geo.K, geo.dist
    terms = _terms(geo)
    pts, res, pv, rms, poses, dets = [], [], [], [], [], []
    for i, v in enumerate(names):
        out = view_residuals(detections[v], K, dist)
        if out is None:
            notes.append(f"view {v}: no board pose")
            continue
        r, rvec, tvec = out
        pts.append(detections[v].image_points)
        res.append(r)
        pv.append(np.full(len(r), len(rms)))
        rms.append(float(np.sqrt(np.mean(np.sum(r ** 2, axis=1)))))
        poses.append((rvec, tvec))
        dets.append(detections[v])
    names = [d.view for d in dets]
    rows, cols = GRID_ROWS, GRID_COLS
    if not dets:
        empty = np.full((rows, cols), np.nan)
        return CameraDiagnostics(geo.camera, geo.size, [], np.zeros(0), np.zeros(0, bool), float("nan"),
                                 np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0, int), float("nan"), np.full(2, np.nan),
                                 np.full(2, np.nan), np.zeros((rows, cols)), empty, empty, empty, empty, ([], []),
                                 _params(geo), np.zeros((0, 0)), [], list(excluded or []),
                                 notes + ["no used view could be evaluated"])
    points, residuals = np.concatenate(pts), np.concatenate(res)
    view_rms = np.asarray(rms)
    limit, _ = outlier_limit(view_rms)
    mag = np.linalg.norm(residuals, axis=1)
    coverage, cell_rms = _binned(points, mag, geo.size)
    cov, cov_names, _ = intrinsics_covariance(dets, poses, K, dist, terms)
    sigma_map = projection_sigma(geo.size, K, dist, cov, terms)
    halves = split_halves(names)
    cv_diff = cv_ratio = np.full((rows, cols), np.nan)
    by_name = {d.view: d for d in dets}
    if min(len(halves[0]), len(halves[1])) >= 3:
        try:
            Ka, da, cova = _fit_half([by_name[v] for v in halves[0]], geo.size, geo, terms)
            Kb, db, covb = _fit_half([by_name[v] for v in halves[1]], geo.size, geo, terms)
            cv_diff = projection_difference(geo.size, Ka, da, Kb, db)
            allowed = np.hypot(projection_sigma(geo.size, Ka, da, cova, terms),
                               projection_sigma(geo.size, Kb, db, covb, terms))
            cv_ratio = cv_diff / np.maximum(allowed, 1e-9)
        except cv2.error as exc:
            notes.append(f"cross-validation: a half could not be solved ({str(exc).splitlines()[0]})")
    else:
        notes.append(f"cross-validation needs ≥ 6 used views (has {len(names)})")
    return CameraDiagnostics(geo.camera, geo.size, names, view_rms, view_rms > limit, float(limit), points, residuals,
                             np.concatenate(pv), float(np.sqrt(np.mean(mag ** 2))), residuals.mean(axis=0),
                             residuals.std(axis=0), coverage, cell_rms, sigma_map, cv_diff, cv_ratio, halves,
                             _params(geo), cov, cov_names, list(excluded or []), notes)


def _params(geo: CameraGeometry) -> dict[str, tuple[float, float]]:
    """name → (value, 1σ): intrinsics (px / unitless), the pose as rotation vector (°) and t (mm)."""
    from scipy.spatial.transform import Rotation

    s = geo.sigma
    out = {"fx": (geo.K[0, 0], s.get("fx", np.nan)), "fy": (geo.K[1, 1], s.get("fy", np.nan)),
           "cx": (geo.K[0, 2], s.get("cx", np.nan)), "cy": (geo.K[1, 2], s.get("cy", np.nan))}
    for i, t in enumerate(_SIGMA_ORDER[:geo.dist.size]):
        out[t] = (geo.dist[i], s.get(t, np.nan))
    rv = np.degrees(Rotation.from_matrix(geo.R).as_rotvec())
    for i, a in enumerate("xyz"):
        out[f"r{a} (°)"] = (rv[i], np.degrees(s.get(f"r{a}", np.nan)))
    for i, a in enumerate("xyz"):
        out[f"t{a} (mm)"] = (geo.t[i], s.get(f"t{a}", np.nan))
    return {k: (float(v), float(e)) for k, (v, e) in out.items()}


@dataclass
class PairDiagnostics:
    """One stereo pair (module docstring): ``baseline_mm``; ``rotation_deg`` angle of the relative
    rotation, ``relative_rvec_deg`` (3,) and ``relative_t_mm`` (3,) (x_right = R·x_left + t);
    ``dy`` (M,) rectified vertical disparity of every common corner (px, left − right) at
    ``dy_points`` (M, 2) left rectified pixels; ``dy_map`` (rows, cols) RMS |dy| per cell (NaN: no
    corner); ``triangulation_rms_mm``; ``views`` common views used; ``size`` the left image's (w, h)."""

    left: str
    right: str
    baseline_mm: float
    rotation_deg: float
    relative_rvec_deg: np.ndarray
    relative_t_mm: np.ndarray
    dy: np.ndarray
    dy_points: np.ndarray
    dy_map: np.ndarray
    triangulation_rms_mm: float
    views: int
    size: tuple[int, int] = (0, 0)

    @property
    def name(self) -> str:
        return f"{self.left}-{self.right}"

    @property
    def dy_rms(self) -> float:
        return float(np.sqrt(np.mean(self.dy ** 2))) if self.dy.size else float("nan")

    def dy_stats(self) -> dict[str, float]:
        """RMS, median |dy|, 95th percentile |dy| and max |dy| (px)."""
        a = np.abs(self.dy)
        if not a.size:
            return dict.fromkeys(("rms", "median", "p95", "max"), float("nan"))
        return {"rms": self.dy_rms, "median": float(np.median(a)), "p95": float(np.percentile(a, 95)),
                "max": float(a.max())}


def pair_diagnostics(left: CameraGeometry, right: CameraGeometry, detections: dict[str, dict[str, BoardDetection]]
                     ) -> PairDiagnostics:
    """Baseline, relative pose, rectified vertical disparity and triangulated board error of a
    pair (stored geometries; ``detections`` camera → view → corners)."""
    from scipy.spatial.transform import Rotation

    from studio.calibration.geometric.extrinsics import ExtrinsicsResult, pair_check

    R = right.R @ left.R.T
    t = right.t - R @ left.t
    ex = ExtrinsicsResult(left.camera, {left.camera: left.R, right.camera: right.R},
                          {left.camera: left.t, right.camera: right.t}, {}, {}, {}, [])
    check = pair_check(left.camera, right.camera, ex, detections,
                       {left.camera: (left.K, left.dist), right.camera: (right.K, right.dist)})
    R1, R2, P1, P2, *_ = cv2.stereoRectify(left.K, left.dist, right.K, right.dist, left.size, R, t.reshape(3, 1), flags=0, alpha=-1)
    dl, dr = detections.get(left.camera, {}), detections.get(right.camera, {})
    dys, where = [], []
    for v in sorted(set(dl) & set(dr)):
        ids, ia, ib = np.intersect1d(dl[v].ids, dr[v].ids, return_indices=True)
        if len(ids) < 6:
            continue
        a = cv2.undistortPoints(dl[v].image_points[ia].reshape(-1, 1, 2), left.K, left.dist, R=R1, P=P1).reshape(-1, 2)
        b = cv2.undistortPoints(dr[v].image_points[ib].reshape(-1, 1, 2), right.K, right.dist, R=R2, P=P2).reshape(-1, 2)
        dys.append(a[:, 1] - b[:, 1])
        where.append(a)
    dy = np.concatenate(dys) if dys else np.zeros(0)
    pts = np.concatenate(where) if where else np.zeros((0, 2))
    _, dy_map = _binned(pts, dy, left.size, min_count=1) if dy.size else (None, np.full((GRID_ROWS, GRID_COLS), np.nan))
    return PairDiagnostics(left.camera, right.camera, check.baseline_mm, check.rotation_deg,
                           np.degrees(Rotation.from_matrix(R).as_rotvec()), t, dy, pts, dy_map,
                           check.triangulation_rms_mm, check.views, left.size)
