"""The UV atlas rasterised once: which triangle each texel lies on, and where.

The topology and the UVs are fixed for a whole performance, so a texel's triangle and barycentric
weights never change; only the vertices move. :func:`rasterize_atlas` finds them once (the shared
z-buffered rasteriser :func:`studio.core.raster.rasterize` run in UV space with a constant depth:
its perspective-correct weights are then affine), and :meth:`TexelSampler.points` gives every
texel's 3D point and normal for a flash's vertices in one gather.

Texel (row i, column j) of an S × S atlas is centred on uv = ((j + ½)/S, 1 − (i + ½)/S).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from studio.core.raster import rasterize
from studio.perfcap.reference import ReferenceMesh
from studio.reconstruct.mesh import vertex_normals

__all__ = ["TexelSampler", "rasterize_atlas"]


@dataclass
class TexelSampler:
    """``rows``, ``cols`` (K,) the covered texels; ``face`` (K,) their triangle; ``bary`` (K, 3)
    weights of the triangle's three geometric vertices (``faces[face]``); ``size`` S."""

    size: int
    rows: np.ndarray
    cols: np.ndarray
    face: np.ndarray
    bary: np.ndarray
    faces: np.ndarray

    @property
    def mask(self) -> np.ndarray:
        """(S, S) bool: texels on the mesh."""
        m = np.zeros((self.size, self.size), bool)
        m[self.rows, self.cols] = True
        return m

    def points(self, vertices: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(K, 3) texel points (mm) and (K, 3) unit normals (interpolated vertex normals) for
        ``vertices`` (N, 3) of the reference topology."""
        v = np.asarray(vertices, np.float64)
        tri = self.faces[self.face]
        p = np.einsum("kj,kjc->kc", self.bary, v[tri])
        vn = vertex_normals(v, self.faces).astype(np.float64)
        n = np.einsum("kj,kjc->kc", self.bary, vn[tri])
        n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
        return p, n

    def image(self, values: np.ndarray, fill=np.nan) -> np.ndarray:
        """(S, S[, C]) image of per-texel ``values`` (K[, C]); ``fill`` elsewhere."""
        values = np.asarray(values)
        out = np.full((self.size, self.size) + values.shape[1:], fill, dtype=values.dtype if values.dtype != bool else bool)
        out[self.rows, self.cols] = values
        return out


def rasterize_atlas(ref: ReferenceMesh) -> TexelSampler:
    """Texel → triangle and weights for ``ref``'s atlas (module docstring)."""
    s = int(ref.atlas_size)
    uv = np.asarray(ref.uv, np.float64)
    px = np.stack([uv[:, 0] * s - 0.5, (1.0 - uv[:, 1]) * s - 0.5], axis=1)
    tri, b0, b1, _ = rasterize(px, np.ones(len(uv)), ref.uv_faces, s, s, cull_back=False)
    rows, cols = np.nonzero(tri >= 0)
    w0, w1 = b0[rows, cols].astype(np.float64), b1[rows, cols].astype(np.float64)
    bary = np.stack([w0, w1, 1.0 - w0 - w1], axis=1)
    return TexelSampler(s, rows.astype(np.int32), cols.astype(np.int32), tri[rows, cols].astype(np.int32),
                        bary, np.asarray(ref.faces, np.int64))
