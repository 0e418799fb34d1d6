"""Compatible meshes, first cut: the reference moved onto each flash's surface.

Issue 11 §1 asks for optical-flow tracking (per camera flow between consecutive assembled frames,
back-projected and fused, anchor frames against drift; Beeler et al. 2011). This module is the
step before it and the fallback it will be regularised against: every vertex of the previous
flash's tracked mesh is moved along its normal onto the new flash's merged surface, and the
displacements are smoothed by a Laplacian term, per iteration

    min_X  Σ_i w_i ‖x_i − t_i‖²  +  λ ‖L (X − X_prev)‖²                              (mm²)

with t_i = x_i + ((c_i − x_i)·n_i) n_i the point-to-plane target from the closest surface point
c_i (VTK's cell locator via pyvista ``find_closest_cell``), w_i = 1 where that point lies along
the normal (tangential offset ≤ ``max_tangential_mm``, |offset| ≤ ``max_offset_mm``) and 0 where
the flash did not see the vertex (it then follows its neighbours), L the uniform graph Laplacian
of the reference (Sorkine 2006, "Differential representations for mesh processing") and λ
``smoothness``. The sparse system (N × N, one factorisation for the three coordinates) is solved by
scipy's SuperLU.

What it cannot do, by construction: motion *along* the surface (the skin sliding over the cheek
bone, a rigid head turn's tangential part) is never recovered, so a vertex's error against the
material point it started on grows with tangential motion even where it lies on the surface. The
tests measure both (distance to the true surface, and distance to the true material point).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import splu

from studio.reconstruct.mesh import FlashMesh, vertex_normals

__all__ = ["TrackParams", "TrackResult", "Tracker", "uniform_laplacian"]


@dataclass(frozen=True)
class TrackParams:
    smoothness: float = 4.0          # λ, dimensionless (Laplacian rows are unit-weight)
    iterations: int = 3
    max_offset_mm: float = 6.0       # farther than this along the normal: not the same surface
    max_tangential_mm: float = 1.5   # closest point this far off the normal line: a border, a fold


@dataclass
class TrackResult:
    """``vertices`` (N, 3) float64 rig mm; ``matched`` (N,) bool vertices that found the flash's
    surface in the last iteration; ``residual_mm`` (N,) distance to the flash surface (NaN where
    not matched); ``offset_mm`` median |move along the normal| in the first iteration."""

    vertices: np.ndarray
    matched: np.ndarray
    residual_mm: np.ndarray
    offset_mm: float

    def summary(self) -> dict:
        r = self.residual_mm[np.isfinite(self.residual_mm)]
        return {"matched": float(self.matched.mean()),
                "surface_rms_mm": float(np.sqrt(np.mean(r ** 2))) if r.size else None,
                "normal_offset_median_mm": self.offset_mm}


def uniform_laplacian(n: int, faces: np.ndarray) -> sp.csr_matrix:
    """(n, n) graph Laplacian I − D⁻¹A of a triangle mesh's edges (isolated vertices: zero rows)."""
    f = np.asarray(faces, np.int64)
    i = np.concatenate([f[:, 0], f[:, 1], f[:, 2], f[:, 1], f[:, 2], f[:, 0]])
    j = np.concatenate([f[:, 1], f[:, 2], f[:, 0], f[:, 0], f[:, 1], f[:, 2]])
    a = sp.coo_matrix((np.ones(len(i)), (i, j)), shape=(n, n)).tocsr()
    a.data[:] = 1.0  # duplicate edges summed: back to adjacency
    deg = np.asarray(a.sum(axis=1)).ravel()
    inv = np.divide(1.0, deg, out=np.zeros_like(deg), where=deg > 0)
    return (sp.diags((deg > 0).astype(float)) - sp.diags(inv) @ a).tocsr()


class Tracker:
    """Tracks one reference topology (``faces``, N vertices) through flash meshes."""

    def __init__(self, n_vertices: int, faces: np.ndarray, params: TrackParams | None = None):
        self.faces = np.asarray(faces, np.int32)
        self.params = params or TrackParams()
        lap = uniform_laplacian(n_vertices, self.faces)
        self._ltl = (lap.T @ lap).tocsc()
        self.n = int(n_vertices)

    def _closest(self, surface, points: np.ndarray) -> np.ndarray:
        _, closest = surface.find_closest_cell(points, return_closest_point=True)
        return np.asarray(closest, np.float64)

    def track(self, previous: np.ndarray, mesh: FlashMesh) -> TrackResult:
        """The reference's vertices on ``mesh``'s surface, starting from ``previous`` (N, 3) mm."""
        from studio.perfcap.reference import _polydata

        p = self.params
        surface = _polydata(mesh.vertices, mesh.faces)
        x_prev = np.asarray(previous, np.float64)
        x = x_prev.copy()
        lam = float(p.smoothness)
        first_offset = float("nan")
        matched = np.zeros(self.n, bool)
        for it in range(max(1, p.iterations)):
            n = vertex_normals(x, self.faces).astype(np.float64)
            c = self._closest(surface, x)
            delta = c - x
            d = np.einsum("ij,ij->i", delta, n)
            tangential = np.linalg.norm(delta - d[:, None] * n, axis=1)
            matched = (np.abs(d) <= p.max_offset_mm) & (tangential <= p.max_tangential_mm)
            if it == 0:
                first_offset = float(np.median(np.abs(d[matched]))) if matched.any() else float("nan")
            if not matched.any():
                break
            target = x + d[:, None] * n
            w = matched.astype(float)
            # ε keeps the system definite where a whole component is unmatched (it stays put)
            a = (sp.diags(w + 1e-6) + lam * self._ltl).tocsc()
            rhs = w[:, None] * target + 1e-6 * x + lam * (self._ltl @ x_prev)
            x = splu(a).solve(rhs)
        c = self._closest(surface, x)
        residual = np.where(matched, np.linalg.norm(c - x, axis=1), np.nan)
        return TrackResult(x, matched, residual, first_offset)
