"""The merged mesh of one flash: triangles in rig mm with six-primary colour per vertex, and its
quality figures.

Vertex attributes come from the dual-colour clouds: each vertex takes the confidence- and
distance-weighted mean of its ``k`` nearest cloud points (scipy's k-d tree) for the clear and the
filtered colour and the confidence; ``support`` is how many pairs have one of those points within
``support_mm`` of it (1 = seen by one pair, up to 4).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from studio.reconstruct.cloud import DualColourCloud

__all__ = ["FlashMesh", "attach_attributes", "mesh_quality", "vertex_normals"]


@dataclass
class FlashMesh:
    """A flash's mesh: ``vertices`` (N, 3) float32 rig mm, ``faces`` (F, 3) int32, ``normals``
    (N, 3) float32, ``clear``/``filtered`` (N, 3) float32 linear RGB, ``confidence`` (N,) float32,
    ``support`` (N,) uint8 pairs that saw the vertex; ``take``, ``flash`` and ``meta``."""

    vertices: np.ndarray
    faces: np.ndarray
    normals: np.ndarray
    clear: np.ndarray
    filtered: np.ndarray
    confidence: np.ndarray
    support: np.ndarray
    take: str = ""
    flash: int = -1
    meta: dict = field(default_factory=dict)

    @property
    def n_vertices(self) -> int:
        return int(len(self.vertices))

    @property
    def n_faces(self) -> int:
        return int(len(self.faces))

    def six(self) -> np.ndarray:
        """(N, 6) the six primaries per vertex: clear RGB then filtered RGB."""
        return np.concatenate([self.clear, self.filtered], axis=1)


def vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area-weighted unit vertex normals (N, 3) float32 (sums by ``np.bincount``: a 500k-triangle
    mesh in a few tens of ms)."""
    v = np.asarray(vertices, np.float64)
    f = np.asarray(faces, np.int64)
    fn = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    n = np.zeros_like(v)
    idx = f.ravel()
    for c in range(3):
        n[:, c] = np.bincount(idx, weights=np.repeat(fn[:, c], 3), minlength=len(v))
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    return n.astype(np.float32)


def attach_attributes(vertices: np.ndarray, faces: np.ndarray, cloud: DualColourCloud, *, k: int = 8,
                      support_mm: float = 1.0, take: str = "", flash: int = -1) -> FlashMesh:
    """A :class:`FlashMesh` of a triangle mesh with colours, confidence and support from ``cloud``."""
    v = np.asarray(vertices, np.float32)
    f = np.asarray(faces, np.int32)
    n = len(v)
    if n == 0 or len(cloud) == 0:
        z3 = np.zeros((n, 3), np.float32)
        return FlashMesh(v, f, z3, z3.copy(), z3.copy(), np.zeros(n, np.float32), np.zeros(n, np.uint8), take, flash)
    tree = cKDTree(cloud.points)
    kk = min(k, len(cloud))
    dist, idx = tree.query(v, k=kk, workers=-1)
    dist = dist.reshape(n, kk)
    idx = idx.reshape(n, kk)
    wts = np.maximum(cloud.confidence[idx], 1e-3) / (dist + 0.1)
    wts /= wts.sum(axis=1, keepdims=True)
    clear = (cloud.clear[idx] * wts[..., None]).sum(1)
    filt = (cloud.filtered[idx] * wts[..., None]).sum(1)
    conf = (cloud.confidence[idx] * wts).sum(1)
    # pairs with a point near the vertex (among its k nearest points)
    near_pair = np.where(dist <= support_mm, cloud.pair[idx], -1)
    support = np.zeros(n, np.uint8)
    for pk in np.unique(cloud.pair):
        support += (near_pair == pk).any(axis=1).astype(np.uint8)
    return FlashMesh(v, f, vertex_normals(v, f), clear.astype(np.float32), filt.astype(np.float32),
                     conf.astype(np.float32), support, take, flash)


def mesh_quality(mesh: FlashMesh) -> dict:
    """Quality figures of a mesh: size, area (mm²), edge lengths (mm), boundary edges (holes and
    the rim), the share of vertices seen by ≥ 2 pairs, confidence."""
    v = mesh.vertices.astype(np.float64)
    f = mesh.faces
    out = {"vertices": mesh.n_vertices, "triangles": mesh.n_faces}
    if mesh.n_faces == 0:
        return out | {"area_mm2": 0.0}
    e1, e2 = v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]
    out["area_mm2"] = float(0.5 * np.linalg.norm(np.cross(e1, e2), axis=1).sum())
    edges = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
    lengths = np.linalg.norm(v[edges[:, 0]] - v[edges[:, 1]], axis=1)
    out["edge_median_mm"] = float(np.median(lengths))
    key = np.sort(edges[:, 0].astype(np.int64) * (len(v) + 1) + edges[:, 1])
    starts = np.flatnonzero(np.r_[True, key[1:] != key[:-1]])
    counts = np.diff(np.r_[starts, len(key)])
    out["boundary_edges"] = int((counts == 1).sum())
    out["non_manifold_edges"] = int((counts > 2).sum())
    out["seen_by_two_or_more"] = float((mesh.support >= 2).mean())
    out["confidence_median"] = float(np.median(mesh.confidence))
    return out
