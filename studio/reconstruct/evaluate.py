"""Reconstruction measured against the virtual rig's ground truth (benchmarks, tests, and the
viewer's "error to truth" colouring on virtual sessions). The pipeline itself never imports this.

The *face region* is the face oval of the subject's UV layout (:meth:`FaceLayout.regions`
``face`` ≥ ½) without the open eyes (``eyes`` ≥ ½: the eyeballs, which no skin-capture method
reconstructs as skin and the truth models as a smooth cap). Depth errors are along the optical
axis of the clear (left) camera of each pair, in mm: reconstructed minus true (> 0: behind the
true surface).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from studio.reconstruct.rectify import Rectification

__all__ = ["TruthErrors", "truth_errors_for", "rig_to_truth", "mesh_depth_errors", "covisible_in_camera", "face_region", "TruthView", "truth_view", "disparity_errors", "error_stats", "points_depth_errors",
           "true_disparity", "covisible"]


def face_region(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Bool mask of the face region (see the module docstring) at UV coordinates ``u``, ``v``."""
    from studio.synth.face_layout import DEFAULT_LAYOUT, uv_to_mm

    x, y = uv_to_mm(u, v)
    reg = DEFAULT_LAYOUT.regions(x, y)
    return (reg["face"] >= 0.5) & (reg["eyes"] < 0.5)


@dataclass
class TruthView:
    """One camera's truth at one flash: depth (H, W) mm (0 = not the subject), face (H, W) bool."""

    depth: np.ndarray
    face: np.ndarray


def truth_view(gt, take: str, cam_id: str, flash: int) -> TruthView:
    """The truth's depth map of a camera at a flash and the face region on it.

    The face region is found by rasterising the true mesh of that flash (its UVs) into the
    camera with the virtual rig's own rasteriser; depth is the truth's stored depth map.
    """
    from studio.core.raster import interpolate, rasterize

    cam = gt.camera(cam_id)
    depth = gt.depth(take, cam_id, flash)
    mesh = gt.mesh()
    verts = gt.vertices(take)[flash]
    px, z = cam.project(verts)
    h, w = depth.shape
    scale = w / cam.width  # truth depth is at the camera's resolution
    tri, b0, b1, _ = rasterize(px * scale, z, mesh.faces, w, h)
    uv = interpolate(mesh.uv, mesh.faces, tri, b0, b1)
    face = np.zeros((h, w), bool)
    face[tri >= 0] = face_region(uv[:, 0], uv[:, 1])
    return TruthView(depth, face & (depth > 0))


def _bilinear_valid(img: np.ndarray, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Bilinear samples of ``img`` at (x, y) and whether all four neighbours are > 0."""
    h, w = img.shape
    x0 = np.floor(x).astype(int)
    y0 = np.floor(y).astype(int)
    inside = (x0 >= 0) & (y0 >= 0) & (x0 < w - 1) & (y0 < h - 1)
    x0c, y0c = np.clip(x0, 0, w - 2), np.clip(y0, 0, h - 2)
    fx, fy = x - x0c, y - y0c
    a, b = img[y0c, x0c], img[y0c, x0c + 1]
    c, d = img[y0c + 1, x0c], img[y0c + 1, x0c + 1]
    ok = inside & (a > 0) & (b > 0) & (c > 0) & (d > 0)
    val = (1 - fy) * ((1 - fx) * a + fx * b) + fy * ((1 - fx) * c + fx * d)
    return val, ok


def points_depth_errors(points_rig: np.ndarray, cam, truth: TruthView) -> tuple[np.ndarray, np.ndarray]:
    """Depth errors (N,) mm of rig points seen by a camera (reconstructed z − true z at the
    point's pixel), and (N,) bool: the pixel is in the face region and has a true depth.

    ``cam`` is anything with ``to_camera`` and ``project`` (a reconstruction
    :class:`~studio.reconstruct.cameras.Camera`).
    """
    p = np.asarray(points_rig, dtype=np.float64).reshape(-1, 3)
    z = cam.to_camera(p)[:, 2]
    px = cam.project(p)
    zt, ok = _bilinear_valid(truth.depth, px[:, 0], px[:, 1])
    xi = np.clip(np.round(px[:, 0]).astype(int), 0, truth.face.shape[1] - 1)
    yi = np.clip(np.round(px[:, 1]).astype(int), 0, truth.face.shape[0] - 1)
    ok &= truth.face[yi, xi]
    return z - zt, ok


def covisible(rect: Rectification, truth_left: TruthView, truth_right: TruthView, tol_mm: float = 1.0) -> np.ndarray:
    """(H, W) bool: rectified-left pixels whose true surface point the right camera also sees
    (its depth there within ``tol_mm`` of the right camera's true depth map: not occluded)."""
    h, w = rect.size[1], rect.size[0]
    src = rect.map_left.reshape(-1, 2).astype(np.float64)
    zt, ok = _bilinear_valid(truth_left.depth, src[:, 0], src[:, 1])
    cam = rect.pair.left
    norm = cv2.undistortPoints(src.reshape(-1, 1, 2), cam.K, cam.dist).reshape(-1, 2)
    x_cam = np.c_[norm, np.ones(len(norm))] * np.where(ok, zt, 1.0)[:, None]
    X = (x_cam - cam.t) @ cam.R
    right = rect.pair.right
    zr = right.to_camera(X)[:, 2]
    pr = right.project(X)
    zt_r, ok_r = _bilinear_valid(truth_right.depth, pr[:, 0], pr[:, 1])
    return (ok & ok_r & (np.abs(zr - zt_r) < tol_mm)).reshape(h, w)


def disparity_errors(rect: Rectification, disparity: np.ndarray, truth: TruthView,
                     truth_right: TruthView | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Depth errors of a rectified-left disparity map (H, W) px (NaN = no match) against the
    left camera's truth.

    Returns (errors (H, W) mm, NaN where not evaluated; face (H, W) bool: rectified pixels in the
    face region with a true depth — the denominator of coverage). Given the right camera's truth,
    only pixels both cameras see (:func:`covisible`) are evaluated and counted.
    """
    h, w = disparity.shape
    src = rect.map_left
    zt, ok = _bilinear_valid(truth.depth, src[..., 0].ravel(), src[..., 1].ravel())
    xi = np.clip(np.round(src[..., 0]).astype(int), 0, truth.face.shape[1] - 1).ravel()
    yi = np.clip(np.round(src[..., 1]).astype(int), 0, truth.face.shape[0] - 1).ravel()
    face = (ok & truth.face[yi, xi]).reshape(h, w) & rect.valid("left")
    if truth_right is not None:
        face &= covisible(rect, truth, truth_right)
    zr = rect.depth_of_disparity(disparity)
    ys, xs = np.mgrid[0:h, 0:w]
    f, cx, cy = rect.focal, rect.P1[0, 2], rect.P1[1, 2]
    X = np.stack([(xs - cx) / f * zr, (ys - cy) / f * zr, zr], -1).reshape(-1, 3)
    z_cam = (X @ rect.R1)[:, 2].reshape(h, w)  # rectified-left → left camera: R1ᵀ·x
    err = np.where(face & np.isfinite(z_cam), z_cam - zt.reshape(h, w), np.nan)
    return err, face


def error_stats(errors: np.ndarray, face: np.ndarray | None = None) -> dict:
    """Median and 95th percentile of |error| (mm), mean signed error, and coverage (evaluated
    pixels over face pixels) of an error map or vector (NaN = not reconstructed)."""
    e = np.asarray(errors, dtype=np.float64).ravel()
    good = np.isfinite(e)
    a = np.abs(e[good])
    out = {"n": int(good.sum())}
    if a.size:
        out.update(median=float(np.median(a)), p95=float(np.percentile(a, 95)), mean_signed=float(e[good].mean()),
                   rms=float(np.sqrt(np.mean(a ** 2))))
    else:
        out.update(median=float("nan"), p95=float("nan"), mean_signed=float("nan"), rms=float("nan"))
    if face is not None:
        out["coverage"] = float(good.sum() / max(int(np.asarray(face).sum()), 1))
    return out


def true_disparity(rect: Rectification, truth: TruthView) -> np.ndarray:
    """The true disparity (H, W) px of every rectified-left pixel from the left camera's true
    depth (NaN where the truth has no depth)."""
    h, w = rect.size[1], rect.size[0]
    src = rect.map_left.reshape(-1, 2).astype(np.float64)
    zt, ok = _bilinear_valid(truth.depth, src[:, 0], src[:, 1])
    cam = rect.pair.left
    norm = cv2.undistortPoints(src.reshape(-1, 1, 2), cam.K, cam.dist).reshape(-1, 2)
    x_cam = np.c_[norm, np.ones(len(norm))] * zt[:, None]
    z_rect = (x_cam @ rect.R1.T)[:, 2]
    d = rect.disparity_of_depth(np.where(ok, z_rect, np.nan))
    return np.where(ok, d, np.nan).reshape(h, w).astype(np.float32)


def covisible_in_camera(gt, take: str, flash: int, left_id: str, right_id: str, left: TruthView,
                        tol_mm: float = 1.0) -> np.ndarray:
    """(H, W) bool on the left camera's image: pixels whose true surface point the right camera
    of the pair also sees."""
    cam_l, cam_r = gt.camera(left_id), gt.camera(right_id)
    h, w = left.depth.shape
    ys, xs = np.nonzero(left.depth > 0)
    z = left.depth[ys, xs].astype(np.float64)
    norm = cv2.undistortPoints(np.c_[xs, ys].astype(np.float64).reshape(-1, 1, 2), cam_l.K, cam_l.dist).reshape(-1, 2)
    X = ((np.c_[norm, np.ones(len(norm))] * z[:, None]) - cam_l.t) @ cam_l.R
    pr, zr = cam_r.project(X)
    dr = gt.depth(take, right_id, flash)
    zt, ok = _bilinear_valid(dr, pr[:, 0], pr[:, 1])
    out = np.zeros((h, w), bool)
    out[ys, xs] = ok & (np.abs(zr - zt) < tol_mm)
    return out


def mesh_depth_errors(gt, take: str, flash: int, vertices: np.ndarray, faces: np.ndarray,
                      pairs: list[int] | None = None) -> dict:
    """The mesh's depth error in every clear camera against the truth, face region.

    The mesh (rig = truth world frame on virtual sessions with true cameras) is rasterised into
    each pair's clear camera with the virtual rig's rasteriser; per pixel of the face region that
    both cameras of the pair see: error = mesh depth − true depth (mm). Returns ``errors`` (all
    evaluated pixels' errors, 1-D), ``coverage`` (pixels with a mesh depth over face pixels that
    some camera pair sees, per camera and overall) and per-camera statistics.
    """
    from studio.core.raster import rasterize

    v = np.asarray(vertices, np.float64)
    f = np.asarray(faces, np.int64)
    out_err, per_cam, n_face, n_hit = [], {}, 0, 0
    for k in (pairs or sorted({c.pair for c in gt.cameras.values()})):
        left, right = gt.pair(k)
        tv = truth_view(gt, take, left.id, flash)
        face = tv.face & covisible_in_camera(gt, take, flash, left.id, right.id, tv)
        px, z = left.project(v)
        h, w = tv.depth.shape
        # the reconstruction's triangles may face either way in a camera: no culling
        _, _, _, zbuf = rasterize(px, z, f, w, h, cull_back=False)
        hit = face & np.isfinite(zbuf)
        err = (zbuf - tv.depth)[hit]
        out_err.append(err)
        n_face += int(face.sum())
        n_hit += int(hit.sum())
        per_cam[left.id] = error_stats(err) | {"coverage": float(hit.sum() / max(face.sum(), 1))}
    errors = np.concatenate(out_err) if out_err else np.zeros(0)
    return {"errors": errors, "coverage": n_hit / max(n_face, 1), "per_camera": per_cam,
            **{k: v for k, v in error_stats(errors).items()}}


def rig_to_truth(cameras: dict, truth_cameras: dict) -> tuple[np.ndarray, np.ndarray, float]:
    """The rigid motion (R, t) with ``X_truth = R · X_rig + t`` that takes the calibration's rig
    frame onto the virtual rig's world frame, from the cameras both know: Kabsch (1976) on their
    centres, and the residual RMS (mm) of the fit. With true cameras as the calibration it is the
    identity; a geometric calibration that put its rig frame elsewhere (a camera, a board pose)
    is moved onto the truth by it."""
    ids = sorted(set(cameras) & set(truth_cameras))
    if len(ids) < 3:
        raise ValueError(f"the calibration and the truth share {len(ids)} camera(s); 3 are needed to align them")
    a = np.array([cameras[i].centre for i in ids], float)
    b = np.array([np.asarray(truth_cameras[i].centre, float) for i in ids])
    ca, cb = a.mean(0), b.mean(0)
    u, _, vt = np.linalg.svd((a - ca).T @ (b - cb))
    d = np.sign(np.linalg.det(vt.T @ u.T))
    R = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
    t = cb - R @ ca
    rms = float(np.sqrt(np.mean(np.sum((a @ R.T + t - b) ** 2, axis=1))))
    return R, t, rms


class TruthErrors:
    """Signed error (mm) of reconstructed points to the virtual rig's true surface at a flash.

    Per point: the distance to the tangent plane of the nearest true vertex (its area-weighted
    normal), positive when the point lies *behind* the true surface as the cameras see it (inside
    the head) — the sign of :func:`mesh_depth_errors` (reconstructed minus true depth). The true
    mesh of the flash is the truth's vertices of that flash with the subject's faces; points in the
    calibration's rig frame are moved onto the truth's frame by :func:`rig_to_truth`. Points
    farther than ``max_mm`` from any true vertex (no true surface near: the backdrop) get NaN.
    Thread-safe for reading; caches one take's vertices.
    """

    def __init__(self, truth_root, cameras: dict, max_mm: float = 10.0):
        from studio.synth.truth import GroundTruth

        self.gt = GroundTruth(truth_root)
        self.R, self.t, self.alignment_rms_mm = rig_to_truth(cameras, self.gt.cameras)
        self.max_mm = float(max_mm)
        self._faces = np.asarray(self.gt.mesh().faces, np.int64)
        eye = np.mean([np.asarray(c.centre, float) for c in self.gt.cameras.values()], axis=0)
        self._eye = eye
        self._take: tuple[str, np.ndarray] | None = None

    def has(self, take: str, flash: int) -> bool:
        rec = self.gt.recordings.get(take)
        return rec is not None and (self.gt.root / "takes" / take / "vertices.npy").exists() and \
            0 <= flash < len(self._vertices(take))

    def _vertices(self, take: str) -> np.ndarray:
        if self._take is None or self._take[0] != take:
            self._take = (take, np.load(self.gt.root / "takes" / take / "vertices.npy", mmap_mode="r",
                                        allow_pickle=False))
        return self._take[1]

    def __call__(self, take: str, flash: int, points: np.ndarray) -> np.ndarray:
        """(N,) float32 signed errors (mm) of rig points (N, 3) at ``flash`` of ``take``."""
        from scipy.spatial import cKDTree

        from studio.reconstruct.mesh import vertex_normals

        verts = np.asarray(self._vertices(take)[flash], np.float64)
        normals = vertex_normals(verts, self._faces).astype(np.float64)
        flip = np.sum(normals * (self._eye - verts), axis=1) < 0       # outward: toward the rig
        normals[flip] *= -1
        p = np.asarray(points, np.float64).reshape(-1, 3) @ self.R.T + self.t
        dist, idx = cKDTree(verts).query(p, workers=-1)
        err = -np.sum((p - verts[idx]) * normals[idx], axis=1)       # + behind the true surface
        return np.where(dist <= self.max_mm, err, np.nan).astype(np.float32)


def truth_errors_for(session_root, cameras: dict) -> TruthErrors | None:
    """The error-to-truth provider of a virtual session (``studio synth --out`` folders keep the
    truth beside the session: ``<out>/truth``), or None for a session without one."""
    from pathlib import Path

    root = Path(session_root).parent / "truth"
    if not (root / "truth.json").is_file():
        return None
    return TruthErrors(root, cameras)
