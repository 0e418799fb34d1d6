"""The rig's calibrated cameras as ``UsdGeomCamera`` prims, in the same frame as the take's mesh.

From the geometric calibration (:mod:`studio.calibration.geometric.store`): ``x_cam = R · X_rig + t``
in mm with OpenCV camera axes (x right, y down, z forward); ``K`` in px, pixel centres at integer
coordinates. A USD camera looks down its −Z with +Y up (UsdGeomCamera), so its local axes are the
OpenCV ones turned 180° about x: ``x_usd = F · x_cv``, ``F = diag(1, −1, −1)``. The camera's local
→ parent transform is therefore ``X_rig = Rᵀ F · x_usd − Rᵀ t``; authored under ``/Take``, whose own
180° turn about x (the mesh's, :func:`studio.perfcap.export.new_take_stage`) then applies to both.

Lens and filmback: UsdGeomCamera measures focal length and apertures in *tenths of a scene unit*
(the stage is mm, so tenths of mm). A calibration knows pixels, not the sensor's size, so the
filmback is given a 35 mm-equivalent width (36 mm across the image): pixel pitch p = 36 / W mm,
``focalLength = 10 · p · fx``, ``horizontalAperture = 10 · p · W``, ``verticalAperture = 10 · p ·
H · fx / fy`` (so a non-square pixel keeps its vertical field of view) and the principal point as
aperture offsets: ``horizontalApertureOffset = 10 · p · ((W − 1)/2 − cx)``, ``verticalApertureOffset
= 10 · p · fx/fy · (cy − (H − 1)/2)`` (film y up). Only ratios enter the projection, so any pitch
gives the same pictures; 35 mm-equivalent focal lengths are what artists read. Lens distortion
has no UsdGeomCamera attribute: ``K``, the OpenCV distortion coefficients and the image size are
kept as custom ``studio:*`` attributes (render undistorted plates to match the USD camera).
"""

from __future__ import annotations

import numpy as np

__all__ = ["FILMBACK_WIDTH_MM", "camera_matrix", "define_camera", "define_rig"]

FILMBACK_WIDTH_MM = 36.0  # 35 mm-equivalent (full-frame) sensor width across the image
_F = np.diag([1.0, -1.0, -1.0])


def camera_matrix(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """The camera's local → rig transform as a USD row-vector matrix (4, 4) (``p_rig = p_local · M``)."""
    R = np.asarray(R, np.float64).reshape(3, 3)
    t = np.asarray(t, np.float64).reshape(3)
    M = np.eye(4)
    M[:3, :3] = (R.T @ _F).T   # row-vector form of A = Rᵀ F
    M[3, :3] = -R.T @ t        # the camera centre in the rig frame, mm
    return M


def define_camera(stage, path: str, geometry, *, clipping_mm: tuple[float, float] = (10.0, 10000.0)):
    """A ``UsdGeomCamera`` at ``path`` from one :class:`CameraGeometry` (module docstring)."""
    from pxr import Gf, Sdf, UsdGeom, Vt

    cam = UsdGeom.Camera.Define(stage, path)
    W, H = geometry.size
    K = geometry.K
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    p = FILMBACK_WIDTH_MM / W
    cam.CreateProjectionAttr(UsdGeom.Tokens.perspective)
    cam.CreateFocalLengthAttr(float(10 * p * fx))
    cam.CreateHorizontalApertureAttr(float(10 * p * W))
    cam.CreateVerticalApertureAttr(float(10 * p * H * fx / fy))
    cam.CreateHorizontalApertureOffsetAttr(float(10 * p * ((W - 1) / 2 - cx)))
    cam.CreateVerticalApertureOffsetAttr(float(10 * p * fx / fy * (cy - (H - 1) / 2)))
    cam.CreateClippingRangeAttr(Gf.Vec2f(*map(float, clipping_mm)))
    cam.AddTransformOp().Set(Gf.Matrix4d(*camera_matrix(geometry.R, geometry.t).ravel().tolist()))
    prim = cam.GetPrim()
    prim.CreateAttribute("studio:K", Sdf.ValueTypeNames.Matrix3d, custom=True).Set(Gf.Matrix3d(*K.ravel().tolist()))
    prim.CreateAttribute("studio:distortion", Sdf.ValueTypeNames.DoubleArray, custom=True).Set(
        Vt.DoubleArray(geometry.dist.tolist()))
    prim.CreateAttribute("studio:imageSize", Sdf.ValueTypeNames.Int2, custom=True).Set(Gf.Vec2i(int(W), int(H)))
    prim.SetCustomDataByKey("studio:camera", geometry.camera)
    prim.SetCustomDataByKey("studio:convention",
                            "x_cam = R X_rig + t (mm, OpenCV axes); studio:K is K in px, rows as OpenCV writes it; "
                            "studio:distortion OpenCV order k1 k2 p1 p2 [k3 ...]")
    return cam


def define_rig(stage, cameras: dict, parent: str = "/Take/Rig") -> dict[str, str]:
    """Every camera (id → CameraGeometry) under ``parent``; returns id → prim path."""
    from pxr import Tf, UsdGeom

    UsdGeom.Scope.Define(stage, parent)
    return {cid: define_camera(stage, f"{parent}/{Tf.MakeValidIdentifier(cid)}", g).GetPath().pathString
            for cid, g in cameras.items()}
