"""Geometry for showing a flash: a display mesh within a triangle budget, curvature, camera
frustums, display colours. Qt-free (VTK filters and numpy only); the viewer's model
(:mod:`studio.app.viewer`) calls these on engine workers, the panel only draws the result.

Display mesh: a mesh above the budget is simplified with VTK's quadric clustering (Lindstrom 2000,
"Out-of-core simplification of large polygonal models", SIGGRAPH; ``vtkQuadricClustering``: one
vertex per grid cell, placed by the cell's quadric error) — linear time and it releases the GIL, so
the GUI thread keeps running while it works (quadric edge collapse, ``vtkQuadricDecimation``, took
≈ 18 s on a 557k-triangle mesh here; ``fast_simplification`` holds the GIL for ≈ 1 s). Every display
vertex keeps the index of its nearest full-resolution vertex (``source``), through which colours,
confidence and picking read the full mesh's values.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from studio.core.transfer import tone_curve
from studio.reconstruct.mesh import FlashMesh, vertex_normals

__all__ = ["DisplayMesh", "display_mesh", "mean_curvature", "frustum_points", "display_rgb8", "exposure_scale"]


@dataclass
class DisplayMesh:
    """What the viewer draws of a mesh: ``vertices`` (M, 3) float32 mm, ``faces`` (G, 3) int32,
    ``normals`` (M, 3), ``source`` (M,) int64 the nearest vertex of the full mesh, ``reduced``
    whether it was simplified (``full_triangles`` the mesh's own count)."""

    vertices: np.ndarray
    faces: np.ndarray
    normals: np.ndarray
    source: np.ndarray
    reduced: bool
    full_triangles: int


def display_mesh(mesh: FlashMesh, max_triangles: int = 150_000) -> DisplayMesh:
    """The mesh itself when it has at most ``max_triangles``, else its quadric-clustered
    simplification to about that many (module docstring)."""
    v = np.asarray(mesh.vertices, np.float32)
    f = np.asarray(mesh.faces, np.int32).reshape(-1, 3)
    if len(f) <= max_triangles:
        return DisplayMesh(v, f, mesh.normals.astype(np.float32), np.arange(len(v)), False, len(f))
    import pyvista as pv
    import vtk

    poly = pv.PolyData(v, np.c_[np.full(len(f), 3, np.int32), f].ravel())
    # a clustered surface has ≈ 2 triangles per occupied cell; a face-like sheet occupies cells ∝
    # its area / cell², so the cell size follows from the mesh's area and the budget
    e1, e2 = v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]
    area = 0.5 * float(np.linalg.norm(np.cross(e1, e2), axis=1).sum())
    cell = np.sqrt(2.0 * area / max_triangles) * 1.05
    span = np.ptp(v, axis=0)
    divisions = np.maximum(np.ceil(span / cell).astype(int), 1)
    filt = vtk.vtkQuadricClustering()
    filt.SetInputData(poly)
    filt.AutoAdjustNumberOfDivisionsOff()
    filt.SetNumberOfDivisions(*[int(d) for d in divisions])
    filt.Update()
    out = pv.wrap(filt.GetOutput())
    dv = np.asarray(out.points, np.float32)
    df = out.faces.reshape(-1, 4)[:, 1:].astype(np.int32) if out.n_cells else np.zeros((0, 3), np.int32)
    _, source = cKDTree(v).query(dv, workers=-1)
    return DisplayMesh(dv, df, vertex_normals(dv, df), np.asarray(source, np.int64), True, len(f))


def mean_curvature(vertices: np.ndarray, faces: np.ndarray, smoothing: int = 30) -> np.ndarray:
    """Mean curvature (M,) in 1/mm per vertex: VTK's ``vtkCurvatures`` (the discrete mean
    curvature of Meyer et al. 2003) of the mesh after ``smoothing`` iterations of Taubin's
    non-shrinking λ|μ smoothing (Taubin 1995, ``vtkWindowedSincPolyDataFilter``, pass band
    0.05) — the fused surface's voxel-scale ripples otherwise dominate the second derivative.
    Sign as VTK's: positive where the surface curves toward its normals' opposite side."""
    import pyvista as pv

    f = np.asarray(faces, np.int32).reshape(-1, 3)
    if len(f) == 0:
        return np.zeros(len(vertices), np.float32)
    poly = pv.PolyData(np.asarray(vertices, np.float32), np.c_[np.full(len(f), 3, np.int32), f].ravel())
    if smoothing:
        poly = poly.smooth_taubin(n_iter=int(smoothing), pass_band=0.05)
    return np.nan_to_num(np.asarray(poly.curvature("mean"), np.float32))


def frustum_points(camera, depth_mm: float) -> np.ndarray:
    """(5, 3) rig-frame points of a camera's viewing pyramid: its centre, then the four image
    corners (top-left, top-right, bottom-right, bottom-left) at ``depth_mm`` along its axis
    (pinhole, distortion ignored: it is a drawing). ``camera`` a reconstruction Camera."""
    w, h = camera.width, camera.height
    corners = np.array([[-0.5, -0.5], [w - 0.5, -0.5], [w - 0.5, h - 0.5], [-0.5, h - 0.5]], float)
    rays = np.c_[corners, np.ones(4)] @ np.linalg.inv(camera.K).T
    pts_cam = rays / rays[:, 2:3] * depth_mm
    pts_rig = (pts_cam - camera.t) @ camera.R        # R^T (x − t)
    return np.vstack([camera.centre[None], pts_rig])


def exposure_scale(linear: np.ndarray, percentile: float = 99.0, target: float = 0.9) -> float:
    """A gain that puts the ``percentile`` of the brightest channel of linear colours (N, 3) at
    ``target`` (an auto exposure for display; camera-linear values have no absolute scale)."""
    a = np.asarray(linear, np.float32)
    if a.size == 0:
        return 1.0
    peak = float(np.percentile(np.nan_to_num(a).max(axis=-1), percentile))
    return target / peak if peak > 1e-6 else 1.0


def display_rgb8(linear: np.ndarray, gain: float = 1.0) -> np.ndarray:
    """uint8 (N, 3) sRGB-encoded (IEC 61966-2-1) colours of camera-linear RGB (N, 3) × ``gain`` —
    for the eye only: a filtered camera's colours are shown as it recorded them."""
    x = np.clip(np.nan_to_num(np.asarray(linear, np.float32)) * gain, 0.0, 1.0)
    return np.round(tone_curve("srgb").encode(x) * 255).astype(np.uint8)
