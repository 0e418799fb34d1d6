"""Every camera's pose in one rig frame, from board views several cameras share.

A *view* is one strobe flash of one board recording (``"<recording>:<flash>"``): the flash is
one instant, so every camera that sees the board in it sees the same board pose. Method:

1. each camera's board pose per view with its intrinsics fixed (``solvePnP``, IPPE then LM);
2. per pair of cameras with common views, their relative pose: the robust mean of the per-view
   relative poses, refined by ``cv2.stereoCalibrate`` (``CALIB_FIX_INTRINSIC`` |
   ``CALIB_USE_EXTRINSIC_GUESS``; kept when it predicts the second camera's corners better —
   :func:`_stereo`); the cameras are linked along the
   spanning tree that maximises shared corners (Prim), from the reference camera — the rig-wide
   board sweep is what links the four stereo pairs (each pair's own sweep is seen by it alone);
3. one **bundle adjustment** over every camera pose (but the reference's) and every board pose:
   the corners' reprojection error (px, through each camera's fixed K and distortion) minimised
   with ``scipy.optimize.least_squares`` (trust-region reflective, the Jacobian's sparsity given,
   Huber loss at 1 px so a stray corner cannot pull the rig; Triggs et al. 2000, "Bundle
   adjustment — a modern synthesis", §3–4). Each camera's intrinsics (fx, fy, cx, cy and the terms
   of the distortion model its own held-out views chose, :mod:`.intrinsics`) are refined in the
   same solve: a stereo pair sees each board pose twice and the rig-wide sweep eight times, which
   constrains focal length against distance better than one camera's views alone, and the pose
   uncertainties then include the intrinsics' (with intrinsics held fixed they come out ≈ 10×
   smaller than the errors measured on the virtual rig).
   1σ of each parameter from the Gauss–Newton covariance ``s²·(JᵀJ)⁻¹`` at the solution
   (``s²`` the residual variance per degree of freedom).

**Rig frame** (stored in every camera's provenance): the reference camera's (the rig's first
camera, e.g. cam1) — origin at its optical centre, OpenCV axes (x right, y down, z forward),
millimetres (the board's unit); ``x_camera = R · X_rig + t``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np
from scipy.optimize import least_squares
from scipy.sparse import lil_matrix
from scipy.spatial.transform import Rotation

from studio.calibration.errors import CalibrationInputError
from studio.calibration.geometric.detect import MIN_CORNERS, BoardDetection

__all__ = ["ExtrinsicsResult", "PairLinkError", "calibrate_rig", "project", "rig_frame_text",
           "project_many", "PairCheck", "pair_check", "MIN_COMMON_VIEWS"]

#: common views two cameras need for their relative pose to count as a link
MIN_COMMON_VIEWS = 3
#: corners a view must share between two cameras to enter their stereo calibration: OpenCV 5's
#: stereoCalibrate starts each view's pose by a DLT that needs ≥ 6 points (it raised on a view
#: with 5 in `studio run` on a tiny virtual shoot)
MIN_COMMON_CORNERS = 6
_TERM = {"k1": 0, "k2": 1, "p1": 2, "p2": 3, "k3": 4}
#: Huber loss scale (px): residuals beyond it count linearly
HUBER_PX = 1.0


class PairLinkError(CalibrationInputError):
    """Cameras that share no board view with the rest: their pose in the rig is unknown."""


def rig_frame_text(reference: str) -> str:
    return (f"camera {reference}'s frame: origin at its optical centre, OpenCV axes (x right, y down, "
            "z forward), millimetres; x_camera = R @ X_rig + t")


@dataclass
class ExtrinsicsResult:
    """Every camera's pose in the rig frame (module docstring).

    ``R`` camera → (3, 3), ``t`` camera → (3,) mm, rig → camera; ``sigma`` camera → 1σ of
    ``rx, ry, rz`` (rad, rotation vector) and ``tx, ty, tz`` (mm); ``rms`` camera → reprojection RMS
    px after the adjustment; ``views`` camera → views used; ``links`` the spanning tree's edges
    (camera a, camera b, common views, link RMS px: b's corners predicted from a's board poses); ``board_poses`` view → (R, t)
    board → rig; ``reference`` the camera defining the rig frame; ``unlinked`` camera → why it has
    no pose (no shared views); ``K``/``dist`` (5,) camera → the intrinsics after the adjustment
    (refined when ``refined_intrinsics``; ``sigma`` then holds fx, fy, cx, cy and the terms too).
    """

    reference: str
    R: dict[str, np.ndarray]
    t: dict[str, np.ndarray]
    sigma: dict[str, dict[str, float]]
    rms: dict[str, float]
    views: dict[str, list[str]]
    links: list[tuple[str, str, int, float]]
    board_poses: dict[str, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)
    rms_total: float = float("nan")
    unlinked: dict[str, str] = field(default_factory=dict)
    K: dict[str, np.ndarray] = field(default_factory=dict)
    dist: dict[str, np.ndarray] = field(default_factory=dict)
    refined_intrinsics: bool = False

    @property
    def rig_frame(self) -> str:
        return rig_frame_text(self.reference)

    def centre(self, cam: str) -> np.ndarray:
        return -self.R[cam].T @ self.t[cam]


def project(points_cam: np.ndarray, K: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """OpenCV's pinhole + (k1, k2, p1, p2, k3) projection of camera-frame points (N, 3) mm → (N, 2) px
    (the model of ``cv2.projectPoints``, vectorised for the adjustment)."""
    d = np.zeros(5)
    d[:min(5, np.size(dist))] = np.ravel(dist)[:5]
    n = len(points_cam)
    return project_many(np.asarray(points_cam, dtype=np.float64), np.broadcast_to(K, (n, 3, 3)),
                        np.broadcast_to(d, (n, 5)))


def project_many(X: np.ndarray, K: np.ndarray, d: np.ndarray) -> np.ndarray:
    """:func:`project` with a K (N, 3, 3) and distortion (N, 5) per point."""
    x, y = X[:, 0] / X[:, 2], X[:, 1] / X[:, 2]
    r2 = x * x + y * y
    k1, k2, p1, p2, k3 = d.T
    radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    return np.stack([K[:, 0, 0] * xd + K[:, 0, 1] * yd + K[:, 0, 2], K[:, 1, 1] * yd + K[:, 1, 2]], axis=1)


def _pose(det: BoardDetection, K, dist):
    ok, rvec, tvec = cv2.solvePnP(det.object_points, det.image_points, K, dist, flags=cv2.SOLVEPNP_IPPE)
    if not ok:
        return None
    rvec, tvec = cv2.solvePnPRefineLM(det.object_points, det.image_points, K, dist, rvec, tvec)
    return cv2.Rodrigues(rvec)[0], tvec.ravel()


def _common(da: BoardDetection, db: BoardDetection):
    ids, ia, ib = np.intersect1d(da.ids, db.ids, return_indices=True)
    return ids, da.object_points[ia], da.image_points[ia], db.image_points[ib]


def _mean_rotation(Rs: np.ndarray) -> np.ndarray:
    """Chordal L2 mean of rotations (N, 3, 3): the sum projected onto SO(3) (Hartley et al. 2013,
    "Rotation averaging", IJCV 103:267, §5.3)."""
    U, _, Vt = np.linalg.svd(Rs.sum(axis=0))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    return U @ D @ Vt


def _link_rms(R, T, views, intr_b) -> float:
    """RMS (px) of camera b's corners predicted from camera a's board poses through (R, T)."""
    Kb, db = intr_b
    sq, n = 0.0, 0
    for (Ra, ta), obj, img_b in views:
        X = obj @ (R @ Ra).T + (R @ ta + T)
        e = project(X, Kb, db) - img_b
        sq += float(np.sum(e ** 2))
        n += len(obj)
    return float(np.sqrt(sq / max(n, 1)))


def _stereo(dets_a, dets_b, poses_a, poses_b, intr_a, intr_b, size):
    """x_b = R·x_a + T from the views both saw (≥ 6 common corners each: OpenCV's pose DLT).

    Start: the chordal mean of the per-view relative rotations and the median relative translation
    (each view's board pose solved in both cameras); then ``cv2.stereoCalibrate`` refines it from
    that guess (``CALIB_USE_EXTRINSIC_GUESS``) and its result is kept only when it predicts camera
    b's corners better — without a guess OpenCV 5.1's stereoCalibrate was seen to end at 67 and
    218 px RMS on two of the virtual rig's pairs. Returns (rms px, R, T, views) or None.
    """
    obj, pa, pb, rel_R, rel_t, checks = [], [], [], [], [], []
    for da, db, (Ra, ta), (Rb, tb) in zip(dets_a, dets_b, poses_a, poses_b):
        _, o, a, b = _common(da, db)
        if len(o) < MIN_COMMON_CORNERS:
            continue
        obj.append(o.astype(np.float32))
        pa.append(a.astype(np.float32).reshape(-1, 1, 2))
        pb.append(b.astype(np.float32).reshape(-1, 1, 2))
        R = Rb @ Ra.T
        rel_R.append(R)
        rel_t.append(tb - R @ ta)
        checks.append(((Ra, ta), o, b))
    if len(obj) < MIN_COMMON_VIEWS:
        return None
    rel_R, rel_t = np.asarray(rel_R), np.asarray(rel_t)
    R0 = _mean_rotation(rel_R)
    # views whose relative rotation is far from the rest (a flipped PnP pose) leave the average
    ang = np.array([np.linalg.norm(Rotation.from_matrix(R @ R0.T).as_rotvec()) for R in rel_R])
    keep = ang <= max(3.0 * np.median(ang), np.radians(0.5))
    R0 = _mean_rotation(rel_R[keep])
    T0 = np.median(rel_t[keep], axis=0)
    best = (_link_rms(R0, T0, checks, intr_b), R0, T0)
    (Ka, da_), (Kb, db_) = intr_a, intr_b
    try:
        out = cv2.stereoCalibrate(obj, pa, pb, Ka, da_, Kb, db_, size, R=R0.copy(), T=T0.reshape(3, 1).copy(),
                                  flags=cv2.CALIB_FIX_INTRINSIC | cv2.CALIB_USE_EXTRINSIC_GUESS,
                                  criteria=(cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 200, 1e-10))
        R1, T1 = np.asarray(out[5]), np.asarray(out[6]).ravel()
        e1 = _link_rms(R1, T1, checks, intr_b)
        if e1 < best[0]:
            best = (e1, R1, T1)
    except cv2.error:
        pass
    return best[0], best[1], best[2], len(obj)


def calibrate_rig(detections: dict[str, dict[str, BoardDetection]],
                  intrinsics: dict[str, tuple[np.ndarray, np.ndarray]], size: dict[str, tuple[int, int]],
                  *, reference: str | None = None, allow_partial: bool = False,
                  free_terms: dict[str, tuple[str, ...]] | None = None) -> ExtrinsicsResult:
    """Every camera's pose in the reference camera's frame (module docstring).

    ``detections`` camera → view name → detection (views named alike across cameras are the same
    flash); ``intrinsics`` camera → (K (3, 3), dist); ``size`` camera → (w, h) px. Raises
    :class:`PairLinkError` naming the cameras no shared view links to the reference — with
    ``allow_partial`` those are left out (``unlinked`` says why) as long as two cameras are linked.
    ``free_terms`` camera → its distortion model's terms (e.g. ``("k1",)``): the adjustment then
    refines every camera's fx, fy, cx, cy and those terms too (the intrinsics given are the start);
    None keeps the intrinsics fixed.
    """
    cams = [c for c in intrinsics if c in detections]
    ref = reference or cams[0]
    good = {c: {v: d for v, d in detections[c].items() if d.n >= MIN_CORNERS} for c in cams}
    # 1. per-camera board poses
    poses = {c: {} for c in cams}
    for c in cams:
        K, dist = intrinsics[c]
        for v, d in good[c].items():
            p = _pose(d, K, dist)
            if p is not None:
                poses[c][v] = p
    # 2. pairwise links, spanning tree from the reference
    weights = {}
    for i, a in enumerate(cams):
        for b in cams[i + 1:]:
            common = sorted(set(poses[a]) & set(poses[b]))
            n = sum(len(np.intersect1d(good[a][v].ids, good[b][v].ids)) for v in common)
            if len(common) >= MIN_COMMON_VIEWS:
                weights[a, b] = weights[b, a] = (n, common)
    placed = {ref: (np.eye(3), np.zeros(3))}
    links = []
    unlinked: dict[str, str] = {}
    while len(placed) < len(cams):
        cand = [(w[0], a, b) for (a, b), w in weights.items() if a in placed and b not in placed]
        if not cand:
            missing = [c for c in cams if c not in placed]
            msg = (f"shares no board view (≥ {MIN_COMMON_VIEWS} flashes seen by both) with camera(s) "
                   f"{', '.join(sorted(placed))}: its place in the rig is unknown. Film the rig-wide board sweep "
                   "(the board held at the face, seen by every pair: recording calibration-board-rig) and calibrate "
                   "again")
            if not allow_partial or len(placed) < 2:
                raise PairLinkError(f"camera(s) {', '.join(missing)} " + msg.replace("shares", "share").replace("its", "their"))
            unlinked = {c: f"camera {c} " + msg for c in missing}
            break
        for _, a, b in sorted(cand, reverse=True):
            common = weights[a, b][1]
            st = _stereo([good[a][v] for v in common], [good[b][v] for v in common], [poses[a][v] for v in common],
                         [poses[b][v] for v in common], intrinsics[a], intrinsics[b], size[a])
            if st is None:
                weights.pop((a, b)), weights.pop((b, a))
                break
            rms, R_ab, T_ab, n_views = st
            Ra, ta = placed[a]
            placed[b] = (R_ab @ Ra, R_ab @ ta + T_ab)
            links.append((a, b, n_views, rms))
            break
    cams = [c for c in cams if c in placed]
    # 3. bundle adjustment: parameters per camera [pose (6, not the reference's)] [fx fy cx cy and
    # its model's distortion terms (when refined)], then per view the board pose (6)
    terms = {c: tuple(free_terms.get(c, ())) if free_terms is not None else () for c in cams}
    layout, n = {}, 0
    for c in cams:
        pose = n if c != ref else -1
        n += 6 if c != ref else 0
        intr = n if free_terms is not None else -1
        n += (4 + len(terms[c])) if free_terms is not None else 0
        layout[c] = (pose, intr)
    off = n
    views = sorted({v for c in cams for v in poses[c]})
    v_index = {v: i for i, v in enumerate(views)}
    x0 = np.zeros(off + 6 * len(views))
    K0 = {c: np.asarray(intrinsics[c][0], dtype=np.float64) for c in cams}
    d0 = {}
    for c in cams:
        d0[c] = np.zeros(5)
        dd = np.asarray(intrinsics[c][1], dtype=np.float64).ravel()[:5]
        d0[c][:dd.size] = dd
        pose, intr = layout[c]
        if pose >= 0:
            R, t = placed[c]
            x0[pose:pose + 6] = np.concatenate([Rotation.from_matrix(R).as_rotvec(), t])
        if intr >= 0:
            x0[intr:intr + 4] = K0[c][0, 0], K0[c][1, 1], K0[c][0, 2], K0[c][1, 2]
            x0[intr + 4:intr + 4 + len(terms[c])] = [d0[c][_TERM[k]] for k in terms[c]]
    for v in views:
        # board → rig from the camera that saw most of it
        c = max((c for c in cams if v in poses[c]), key=lambda c: good[c][v].n)
        Rbc, tbc = poses[c][v]
        Rc, tc = placed[c]
        Rbr = Rc.T @ Rbc
        tbr = Rc.T @ (tbc - tc)
        x0[off + 6 * v_index[v]:off + 6 * v_index[v] + 6] = np.concatenate([Rotation.from_matrix(Rbr).as_rotvec(), tbr])
    obs = []   # (camera, view index, object points, image points, view)
    for c in cams:
        for v in poses[c]:
            d = good[c][v]
            obs.append((c, v_index[v], d.object_points, d.image_points, v))
    n_res = sum(2 * len(o[2]) for o in obs)
    sparsity = lil_matrix((n_res, x0.size), dtype=np.int8)
    row = 0
    for c, vi, obj, _, _ in obs:
        r = slice(row, row + 2 * len(obj))
        pose, intr = layout[c]
        if pose >= 0:
            sparsity[r, pose:pose + 6] = 1
        if intr >= 0:
            sparsity[r, intr:intr + 4 + len(terms[c])] = 1
        sparsity[r, off + 6 * vi:off + 6 * vi + 6] = 1
        row += 2 * len(obj)

    # every observed corner as flat arrays: the residual is one vectorised projection
    obj_all = np.concatenate([o[2] for o in obs])
    img_all = np.concatenate([o[3] for o in obs])
    vi_all = np.concatenate([np.full(len(o[2]), o[1]) for o in obs])
    cam_all = np.concatenate([np.full(len(o[2]), cams.index(o[0])) for o in obs])
    pose_slot = np.array([layout[c][0] for c in cams])[cam_all]
    has_pose = pose_slot >= 0

    def camera_models(x):
        Ks, ds = np.empty((len(cams), 3, 3)), np.empty((len(cams), 5))
        for i, c in enumerate(cams):
            K, d = K0[c].copy(), d0[c].copy()
            intr = layout[c][1]
            if intr >= 0:
                K[0, 0], K[1, 1], K[0, 2], K[1, 2] = x[intr:intr + 4]
                for j, k in enumerate(terms[c]):
                    d[_TERM[k]] = x[intr + 4 + j]
            Ks[i], ds[i] = K, d
        return Ks, ds

    def residuals(x):
        pv = x[off:].reshape(-1, 6)[vi_all]
        X = Rotation.from_rotvec(pv[:, :3]).apply(obj_all) + pv[:, 3:]
        pc = np.zeros((len(X), 6))
        pc[has_pose] = x[pose_slot[has_pose][:, None] + np.arange(6)]
        X = Rotation.from_rotvec(pc[:, :3]).apply(X) + pc[:, 3:]
        Ks, ds = camera_models(x)
        return (project_many(X, Ks[cam_all], ds[cam_all]) - img_all).ravel()

    sol = least_squares(residuals, x0, jac_sparsity=sparsity, method="trf", x_scale="jac", loss="huber",
                        f_scale=HUBER_PX, xtol=1e-9, ftol=1e-9, gtol=1e-9, max_nfev=100)
    res = residuals(sol.x)
    dof = max(res.size - x0.size, 1)
    s2 = float(np.sum(res ** 2) / dof)
    # covariance of the camera parameters only: columns of (JᵀJ)⁻¹ for them (a solve, not an inverse)
    J = sol.jac
    JTJ = (J.T @ J).toarray() if hasattr(J, "toarray") else np.asarray(J).T @ np.asarray(J)
    try:
        cols = np.linalg.solve(JTJ, np.eye(x0.size)[:, :off]) if off else np.zeros((x0.size, 0))
    except np.linalg.LinAlgError:
        cols = np.linalg.pinv(JTJ)[:, :off]
    sd_all = np.sqrt(np.clip(np.diag(cols[:off]) * s2, 0, None)) if off else np.zeros(0)
    Ks, ds = camera_models(sol.x)
    R_out, t_out, K_out, d_out, sigma, used = {}, {}, {}, {}, {}, {}
    for i, c in enumerate(cams):
        pose, intr = layout[c]
        if pose >= 0:
            p = sol.x[pose:pose + 6]
            R_out[c], t_out[c] = Rotation.from_rotvec(p[:3]).as_matrix(), p[3:].copy()
            sigma[c] = dict(zip(("rx", "ry", "rz", "tx", "ty", "tz"), map(float, sd_all[pose:pose + 6])))
        else:
            R_out[c], t_out[c] = np.eye(3), np.zeros(3)
            sigma[c] = dict.fromkeys(("rx", "ry", "rz", "tx", "ty", "tz"), 0.0)
        K_out[c], d_out[c] = Ks[i], ds[i]
        if intr >= 0:
            sigma[c].update(zip(("fx", "fy", "cx", "cy") + terms[c], map(float, sd_all[intr:intr + 4 + len(terms[c])])))
    row = 0
    sq = {c: [0.0, 0] for c in cams}
    for c, vi, obj, _, v in obs:
        e = res[row:row + 2 * len(obj)]
        sq[c][0] += float(np.sum(e ** 2))
        sq[c][1] += len(obj)
        used.setdefault(c, []).append(v)
        row += 2 * len(obj)
    rms = {c: float(np.sqrt(s / max(n, 1))) for c, (s, n) in sq.items()}
    board_poses = {}
    for v, i in v_index.items():
        p = sol.x[off + 6 * i:off + 6 * i + 6]
        board_poses[v] = (Rotation.from_rotvec(p[:3]).as_matrix(), p[3:].copy())
    total = float(np.sqrt(np.sum(res ** 2) / (res.size / 2)))
    return ExtrinsicsResult(ref, R_out, t_out, sigma, rms, used, links, board_poses, total, unlinked,
                            K_out, d_out, free_terms is not None)


@dataclass
class PairCheck:
    """A stereo pair's geometry and how well it triangulates the board.

    ``baseline_mm`` distance of the optical centres; ``rotation_deg`` angle of the relative
    rotation; ``triangulation_rms_mm`` RMS distance of the board corners both cameras saw,
    triangulated (linear DLT on undistorted points, ``cv2.triangulatePoints``) and then rigidly
    fitted (Kabsch) to the board's geometry — scale is not fitted, so a wrong baseline shows;
    ``views`` the common views used.
    """

    left: str
    right: str
    baseline_mm: float
    rotation_deg: float
    triangulation_rms_mm: float
    views: int


def _kabsch_rms(A: np.ndarray, B: np.ndarray) -> float:
    """RMS (units of A, B) after the best rotation + translation of A onto B (no scale)."""
    a, b = A - A.mean(axis=0), B - B.mean(axis=0)
    U, _, Vt = np.linalg.svd(a.T @ b)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    R = U @ D @ Vt
    return float(np.sqrt(np.mean(np.sum((a @ R - b) ** 2, axis=1))))


def pair_check(left: str, right: str, ex: ExtrinsicsResult, detections: dict[str, dict[str, BoardDetection]],
               intrinsics: dict[str, tuple[np.ndarray, np.ndarray]]) -> PairCheck:
    """:class:`PairCheck` of two calibrated cameras over the views both saw (≥ 6 common corners)."""
    Rl, tl, Rr, tr_ = ex.R[left], ex.t[left], ex.R[right], ex.t[right]
    R_rel = Rr @ Rl.T
    baseline = float(np.linalg.norm(ex.centre(left) - ex.centre(right)))
    angle = float(np.degrees(np.linalg.norm(Rotation.from_matrix(R_rel).as_rotvec())))
    sq, n, views = 0.0, 0, 0
    for v in sorted(set(detections.get(left, {})) & set(detections.get(right, {}))):
        _, obj, a, b = _common(detections[left][v], detections[right][v])
        if len(obj) < 6:
            continue
        na = cv2.undistortPoints(a.reshape(-1, 1, 2), *intrinsics[left]).reshape(-1, 2)
        nb = cv2.undistortPoints(b.reshape(-1, 1, 2), *intrinsics[right]).reshape(-1, 2)
        X = cv2.triangulatePoints(np.hstack([Rl, tl[:, None]]), np.hstack([Rr, tr_[:, None]]), na.T, nb.T)
        X = (X[:3] / X[3]).T
        e = _kabsch_rms(X, obj)
        sq += e * e * len(obj)
        n += len(obj)
        views += 1
    return PairCheck(left, right, baseline, angle, float(np.sqrt(sq / n)) if n else float("nan"), views)
