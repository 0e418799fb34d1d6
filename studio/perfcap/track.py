"""Compatible meshes, first cut: the reference moved onto each flash's surface.

Issue 11 §1 asks for optical-flow tracking (per camera flow between consecutive assembled frames,
back-projected and fused, anchor frames against drift; Beeler et al. 2011). This module is the
step before it and the fallback it will be regularised against: every vertex of the previous
flash's tracked mesh is moved along its normal onto the new flash's merged surface, and the
displacements are smoothed by a Laplacian term, per iteration

    min_X  Σ_i w_i ‖x_i − t_i‖²  +  λ ‖L (X − X_prev)‖²                              (mm²)

with t_i = x_i + d_i n_i where the line along the vertex normal n_i meets the tangent plane of the
flash mesh's nearest vertex c_i (normal m_i: d_i = m_i·(c_i − x_i) / m_i·n_i; scipy's k-d tree),
w_i = 1 where c_i lies near that line (≤ ``max_tangential_mm`` off it, |d_i| ≤ ``max_offset_mm``,
planes within 60°) and 0 where the flash did not see the vertex (it then follows its neighbours), L the uniform graph Laplacian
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

    def track(self, previous: np.ndarray, mesh: FlashMesh) -> TrackResult:
        """The reference's vertices on ``mesh``'s surface, starting from ``previous`` (N, 3) mm."""
        p = self.params
        surf = _Surface(mesh)
        x_prev = np.asarray(previous, np.float64)
        x = x_prev.copy()
        lam = float(p.smoothness)
        first_offset = float("nan")
        matched = np.zeros(self.n, bool)
        for it in range(max(1, p.iterations)):
            n = vertex_normals(x, self.faces).astype(np.float64)
            d, tangential = surf.along_normal(x, n)
            matched = np.isfinite(d) & (np.abs(d) <= p.max_offset_mm) & (tangential <= p.max_tangential_mm)
            if it == 0:
                first_offset = float(np.median(np.abs(d[matched]))) if matched.any() else float("nan")
            if not matched.any():
                break
            target = x + np.where(matched, d, 0.0)[:, None] * n
            w = matched.astype(float)
            # ε keeps the system definite where a whole component is unmatched (it stays put)
            a = (sp.diags(w + 1e-6) + lam * self._ltl).tocsc()
            rhs = w[:, None] * target + 1e-6 * x + lam * (self._ltl @ x_prev)
            x = splu(a).solve(rhs)
        residual = np.where(matched, surf.distance(x), np.nan)
        return TrackResult(x, matched, residual, first_offset)


class _Surface:
    """A flash mesh as local planes: the nearest vertex (scipy k-d tree) and its normal. The merged
    meshes are dense (≈ 1 voxel between vertices), so the plane through the nearest vertex is the
    surface to O(h²/R) — microns for h ≈ 1 mm on a face — and the query is milliseconds where VTK's
    closest-cell search from Python took seconds."""

    def __init__(self, mesh: FlashMesh):
        from scipy.spatial import cKDTree

        self.v = np.asarray(mesh.vertices, np.float64)
        self.m = vertex_normals(self.v, mesh.faces).astype(np.float64)
        self.tree = cKDTree(self.v)

    def along_normal(self, x: np.ndarray, n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(signed distance along ``n`` to the nearest vertex's plane, NaN where the planes are more
        than 60° apart; distance of that vertex off the line x + t·n) in mm."""
        _, idx = self.tree.query(x)
        delta = self.v[idx] - x
        m = self.m[idx]
        cos = np.einsum("ij,ij->i", m, n)
        d = np.where(np.abs(cos) >= 0.5, np.einsum("ij,ij->i", m, delta) / np.where(cos == 0, 1.0, cos), np.nan)
        along = np.einsum("ij,ij->i", delta, n)
        return d, np.linalg.norm(delta - along[:, None] * n, axis=1)

    def distance(self, x: np.ndarray) -> np.ndarray:
        """Point-to-plane distance (mm) to the nearest vertex's tangent plane."""
        _, idx = self.tree.query(x)
        return np.abs(np.einsum("ij,ij->i", self.m[idx], self.v[idx] - x))
