"""The reference mesh: one topology and one UV atlas for every flash of every take.

Made once from the neutral take's first good flash mesh (:class:`studio.reconstruct.mesh.FlashMesh`,
rig mm): duplicate points merged and degenerate triangles dropped (VTK ``vtkCleanPolyData``), the
largest connected surface kept (``vtkConnectivityFilter``: stray fragments of the fusion go),
holes up to ``hole_radius_mm`` filled (``vtkFillHolesFilter``, whose hole size is the radius of
the hole's bounding sphere, so the mouth — a slit ≈ 50 mm wide — stays open), triangulated, the
rim's spikes trimmed (:func:`trim_rim`: fewer, larger charts), then
unwrapped by xatlas (Young's atlas generator: charts by normal deviation and planarity, LSCM
parametrisation, packing with ``padding_texels`` between charts; https://github.com/jpcy/xatlas).

xatlas splits vertices where charts meet, so the reference keeps two index sets over the same
triangles: ``faces`` (F, 3) into the geometric ``vertices`` (N, 3) — what tracking moves, one
vertex per surface point, so a seam does not tear the Laplacian — and ``uv_faces`` (F, 3) into
``uv`` (M, 2) (OBJ's ``v``/``vt`` and USD's face-varying ``st`` indices, with ``uv_vertex`` (M,)
giving each UV corner's geometric vertex). ``uv`` is in [0, 1], v up (OBJ/USD convention); the
atlas image row of texel (u, v) is ``(1 − v) · size``.

Stored as ``reference.npz`` (arrays only; read with ``allow_pickle=False``), written atomically.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from studio.reconstruct.mesh import FlashMesh, vertex_normals
from studio.session.atomic import atomic_path

__all__ = ["ReferenceMesh", "ReferenceError", "build_reference", "save_reference", "load_reference", "trim_rim"]

REFERENCE_FORMAT = "studio.perfcap-reference/1"


class ReferenceError(ValueError):
    """A reference mesh that cannot be made or read (names the take/flash or the file)."""


@dataclass
class ReferenceMesh:
    """``vertices`` (N, 3) float64 rig mm, ``faces`` (F, 3) int32, ``normals`` (N, 3) unit (facing
    the cameras), ``uv`` (M, 2) float32 in [0, 1], ``uv_faces`` (F, 3) int32 into ``uv``,
    ``uv_vertex`` (M,) int32 geometric vertex of each UV corner, ``atlas_size`` texels per side;
    ``take``/``flash`` it was made from; ``meta`` figures of the cleaning."""

    vertices: np.ndarray
    faces: np.ndarray
    normals: np.ndarray
    uv: np.ndarray
    uv_faces: np.ndarray
    uv_vertex: np.ndarray
    atlas_size: int
    take: str = ""
    flash: int = -1
    meta: dict = field(default_factory=dict)

    @property
    def n_vertices(self) -> int:
        return int(len(self.vertices))


def _polydata(vertices: np.ndarray, faces: np.ndarray):
    import pyvista as pv

    f = np.asarray(faces, np.int64)
    cells = np.hstack([np.full((len(f), 1), 3, np.int64), f]).ravel()
    return pv.PolyData(np.asarray(vertices, np.float64), cells)


def _faces_of(poly) -> np.ndarray:
    return np.asarray(poly.faces).reshape(-1, 4)[:, 1:].astype(np.int32)


def orient_normals(normals: np.ndarray, vertices: np.ndarray, camera_centres: np.ndarray) -> tuple[np.ndarray, bool]:
    """Normals flipped as a whole so that most face the cameras (the fusion's surface orientation
    is a convention of the marching cubes, not of the face); returns (normals, flipped)."""
    to_cam = np.asarray(camera_centres, float).mean(axis=0) - vertices
    flipped = bool(np.einsum("ij,ij->i", normals, to_cam).mean() < 0)
    return (-normals if flipped else normals), flipped


def trim_rim(faces: np.ndarray, passes: int) -> np.ndarray:
    """``faces`` without the rim's spikes: ``passes`` times, triangles with two or three boundary
    edges (a triangle hanging off the surface by one edge or one vertex — what a fusion's ragged
    border is made of) are dropped. Each spike becomes a chart of its own in xatlas (its normal
    deviates from its neighbours'), so they inflate the chart count without adding face."""
    f = np.asarray(faces, np.int64)
    for _ in range(max(0, int(passes))):
        e = np.sort(np.stack([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]], axis=1), axis=2)   # (F, 3, 2)
        key = e[..., 0] * (int(f.max()) + 1) + e[..., 1]
        _, inverse, counts = np.unique(key.ravel(), return_inverse=True, return_counts=True)
        boundary = (counts[inverse] == 1).reshape(-1, 3).sum(axis=1)
        keep = boundary < 2
        if keep.all():
            break
        f = f[keep]
    return f.astype(np.int32)


def build_reference(mesh: FlashMesh, camera_centres: np.ndarray, *, hole_radius_mm: float = 12.0,
                    atlas_size: int = 512, padding_texels: int = 3, rim_passes: int = 3,
                    chart_max_cost: float = 2.0) -> ReferenceMesh:
    """The reference of ``mesh`` (module docstring); ``camera_centres`` (C, 3) rig mm orient the
    normals; ``rim_passes`` of :func:`trim_rim` after the hole filling; ``chart_max_cost`` xatlas's
    ``ChartOptions.max_cost`` (its default 2: higher grows larger, fewer charts at more stretch).
    Raises :class:`ReferenceError` when nothing face-sized is left."""
    import xatlas

    if mesh.n_faces == 0:
        raise ReferenceError(f"take {mesh.take!r}, flash {mesh.flash}: the mesh has no triangles")
    poly = _polydata(mesh.vertices, mesh.faces).clean()
    n_in = poly.n_cells
    poly = poly.connectivity("largest").clean()
    n_largest = poly.n_cells
    n_open_before = poly.extract_feature_edges(boundary_edges=True, feature_edges=False,
                                               manifold_edges=False, non_manifold_edges=False).n_cells
    poly = poly.fill_holes(hole_radius_mm).triangulate().clean()
    n_open_after = poly.extract_feature_edges(boundary_edges=True, feature_edges=False,
                                              manifold_edges=False, non_manifold_edges=False).n_cells
    v = np.asarray(poly.points, np.float64)
    f = _faces_of(poly)
    n_before_trim = len(f)
    if len(f) and rim_passes:
        f = trim_rim(f, rim_passes)
        used = np.zeros(len(v), bool)
        used[f.ravel()] = True
        remap = np.cumsum(used) - 1
        v, f = v[used], remap[f].astype(np.int32)
    if len(f) < 100:
        raise ReferenceError(f"take {mesh.take!r}, flash {mesh.flash}: only {len(f)} triangles left after "
                             "cleaning; choose another flash (studio perfcap --reference-flash)")
    pack = xatlas.PackOptions()
    pack.resolution = int(atlas_size)
    pack.padding = int(padding_texels)
    pack.bilinear = True
    charts = xatlas.ChartOptions()
    charts.max_cost = float(chart_max_cost)
    atlas = xatlas.Atlas()
    atlas.add_mesh(v.astype(np.float32), f.astype(np.uint32))
    atlas.generate(chart_options=charts, pack_options=pack)
    vmapping, indices, uvs = atlas[0]
    uv_vertex = np.asarray(vmapping, np.int32)
    uv_faces = np.asarray(indices, np.int32).reshape(-1, 3)
    faces = uv_vertex[uv_faces]
    normals, flipped = orient_normals(vertex_normals(v, faces).astype(np.float64), v, camera_centres)
    if flipped:  # keep triangles counter-clockwise seen from the front (the OBJ/USD convention)
        faces, uv_faces = faces[:, ::-1].copy(), uv_faces[:, ::-1].copy()
    meta = {"triangles_in": int(n_in), "triangles_largest_component": int(n_largest),
            "triangles": int(len(faces)), "vertices": int(len(v)), "uv_vertices": int(len(uv_vertex)),
            "boundary_edges_before_filling": int(n_open_before), "boundary_edges_after": int(n_open_after),
            "triangles_trimmed_from_rim": int(n_before_trim - len(f)), "charts": int(atlas.chart_count), "atlas_utilization": float(np.mean(atlas.utilization)),
            "hole_radius_mm": float(hole_radius_mm)}
    return ReferenceMesh(v, faces.astype(np.int32), normals, np.asarray(uvs, np.float32), uv_faces, uv_vertex,
                         int(atlas_size), mesh.take, int(mesh.flash), meta)


def save_reference(path: str | Path, ref: ReferenceMesh) -> Path:
    """Write ``ref`` as an ``.npz`` of plain arrays (atomic)."""
    header = json.dumps({"format": REFERENCE_FORMAT, "take": ref.take, "flash": ref.flash,
                         "atlas_size": ref.atlas_size, "meta": ref.meta})
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            np.savez(fh, vertices=ref.vertices, faces=ref.faces, normals=ref.normals, uv=ref.uv,
                     uv_faces=ref.uv_faces, uv_vertex=ref.uv_vertex, header=np.array(header))
    return Path(path)


def load_reference(path: str | Path) -> ReferenceMesh:
    """Read a reference written by :func:`save_reference` (never unpickles)."""
    try:
        with np.load(path, allow_pickle=False) as z:
            head = json.loads(str(z["header"]))
            if head.get("format") != REFERENCE_FORMAT:
                raise ReferenceError(f"{path}: not a perfcap reference (format {head.get('format')!r})")
            return ReferenceMesh(z["vertices"], z["faces"], z["normals"], z["uv"], z["uv_faces"], z["uv_vertex"],
                                 int(head["atlas_size"]), head["take"], int(head["flash"]), head["meta"])
    except (OSError, KeyError, ValueError) as exc:
        if isinstance(exc, ReferenceError):
            raise
        raise ReferenceError(f"{path}: cannot read the reference mesh ({exc}); re-run studio perfcap") from None
