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

__all__ = ["mesh_depth_errors", "covisible_in_camera", "face_region", "TruthView", "truth_view", "disparity_errors", "error_stats", "points_depth_errors",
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
