"""The virtual subject's head: a procedural, UV-parameterised triangle mesh of an adult face.

The mesh is a regular grid over the UV chart of :mod:`studio.synth.face_layout` (one vertex per
grid node, two triangles per cell; 161² nodes give 51,200 triangles). Each node's face
coordinates (x, y) in mm are wrapped onto an egg-shaped base head — a superellipsoid patch,
x as the horizontal angle at the reference radius, y as the vertical angle, the forehead and
skull curving back above the brows, the lower face more vertical, the jaw narrowing — and
displaced along the base surface's normal by the facial features: brow ridge, eye sockets with the
eyeballs, nose (bridge, tip, alae), cheekbones, philtrum, lips, chin and mentolabial sulcus.
Feature sizes follow average adult anthropometry (Farkas 1994): nose protrusion ≈ 20 mm, eyeball
radius 12 mm, lip protrusion ≈ 5 mm, and are placed from the shared :class:`FaceLayout`.

World frame (mm): X to the subject's left, Y up, Z forward out of the face (right-handed); the
origin is on the head's axis at eye level. A camera in front (+Z) looking back sees the subject's
left on its image's right, like the UV chart.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from studio.synth.face_layout import DEFAULT_LAYOUT, UV_SPAN_MM, FaceLayout, smoothstep, uv_to_mm

__all__ = ["FaceMesh", "make_face_mesh", "vertex_normals", "REFERENCE_RADIUS_MM"]

#: Radius (mm) at which one mm of face coordinate x is one mm of arc (the UV chart's scale).
REFERENCE_RADIUS_MM = 80.0


@dataclass
class FaceMesh:
    """A triangle mesh with UVs. ``vertices`` (N, 3) float32 mm, ``faces`` (F, 3) int32,
    ``uv`` (N, 2) float32 in the layout's UV convention, ``grid`` the (rows, cols) of a
    procedural grid mesh (None for a loaded mesh)."""

    vertices: np.ndarray
    faces: np.ndarray
    uv: np.ndarray
    grid: tuple[int, int] | None = None

    @property
    def n_vertices(self) -> int:
        return int(self.vertices.shape[0])

    @property
    def n_faces(self) -> int:
        return int(self.faces.shape[0])

    def normals(self, vertices: np.ndarray | None = None) -> np.ndarray:
        """Unit vertex normals (N, 3) of these (or other, same-topology) vertex positions."""
        return vertex_normals(self.vertices if vertices is None else vertices, self.faces)

    def face_mm(self) -> tuple[np.ndarray, np.ndarray]:
        """Face coordinates (x, y) mm of every vertex's UV (see :mod:`face_layout`)."""
        return uv_to_mm(self.uv[:, 0].astype(np.float64), self.uv[:, 1].astype(np.float64))


def vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area-weighted unit vertex normals (N, 3) float32 (counter-clockwise faces face outwards)."""
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces)
    fn = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])  # length = 2·area
    n = np.zeros_like(v)
    for k in range(3):
        np.add.at(n, f[:, k], fn)
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    return n.astype(np.float32)


def _bump(x, y, cx, cy, rx, ry, power=2.0):
    """Smooth bump exp(−(d²)^(power/2)) of unit height; d the elliptic distance in radii."""
    d2 = ((x - cx) / rx) ** 2 + ((y - cy) / ry) ** 2
    return np.exp(-np.power(d2, power / 2.0))



#: Centre height (mm) and radii of the egg-shaped base head (a superellipsoid patch).
HEAD_CENTRE_Y = -15.0
HEAD_HALF_HEIGHT = 122.0
HEAD_DEPTH = 94.0
VERTICAL_RADIUS = 110.0  # mm of face y per radian of the vertical angle


def head_profile(y) -> tuple[np.ndarray, np.ndarray]:
    """Half-width ``a`` (mm) of the head at face height y, and the vertical angle φ (rad)."""
    y = np.asarray(y, dtype=np.float64)
    # 74 at the temples and cheekbones, the jaw narrowing toward the chin, the skull rounding
    a = 75.0 - 5.0 * smoothstep((-y - 10.0) / 60.0) - 14.0 * smoothstep((-y - 70.0) / 45.0) \
        - 4.0 * smoothstep((y - 50.0) / 40.0)
    phi = (y - HEAD_CENTRE_Y) / VERTICAL_RADIUS
    return a, phi


def _base_surface(x, y) -> np.ndarray:
    """Base head point (..., 3): a superellipsoid patch, flatter (more vertical) below the eyes."""
    theta = np.asarray(x, dtype=np.float64) / REFERENCE_RADIUS_MM
    a, phi = head_profile(y)
    cphi = np.cos(phi)
    # the lower face is more vertical than an ellipse (exponent < 1 below the centre)
    depth_scale = np.where(phi < 0, np.power(np.clip(cphi, 1e-6, 1), 0.55), cphi)
    width_scale = np.where(phi < 0, np.power(np.clip(cphi, 1e-6, 1), 0.35), np.power(np.clip(cphi, 1e-6, 1), 0.8))
    X = a * width_scale * np.sin(theta)
    Y = HEAD_CENTRE_Y + HEAD_HALF_HEIGHT * np.sin(phi)
    Z = HEAD_DEPTH * depth_scale * np.cos(theta)
    return np.stack([X, Y, Z], axis=-1)


def _features(x, y, L: FaceLayout) -> np.ndarray:
    """Displacement (mm) along the head normal of the facial features at face mm (x, y)."""
    ax = np.abs(x)
    d = np.zeros_like(x)
    # brow ridge and the glabella
    d += 5.0 * _bump(ax, y, L.brow_x - 4.0, L.brow_y + 1.0, 26.0, 9.0) + 3.0 * _bump(x, y, 0, 12.0, 12.0, 9.0)
    # eye sockets, the eyeball (r = 12 mm) showing in them
    r_eye = np.hypot(ax - L.eye_x, (y - L.eye_y) * 1.15)
    d -= 10.0 * _bump(ax, y, L.eye_x, L.eye_y + 1.0, 21.0, 14.0, power=2.5)
    d += 8.5 * np.sqrt(np.clip(1.0 - (r_eye / 13.0) ** 2, 0.0, 1.0))
    # nose: bridge rising from the root to the tip, tip, alae, columella back to the lip
    s = np.clip((L.nose_root_y - y) / (L.nose_root_y - L.nose_tip_y), 0.0, 1.2)
    ridge_h = 5.0 + 17.0 * np.power(np.clip(s, 0, 1), 1.3)
    ridge_w = 6.0 + 6.0 * np.clip(s, 0, 1)
    below_tip = smoothstep((y - (L.nose_tip_y - 9.0)) / 9.0)  # 0 under the tip, 1 above it
    above_root = smoothstep((L.nose_root_y + 8.0 - y) / 10.0)
    d += ridge_h * np.exp(-(x / ridge_w) ** 2) * below_tip * above_root
    d += 6.0 * _bump(ax, y, L.nose_width - 5.0, L.nose_tip_y + 2.0, 7.0, 6.5)
    d += 4.0 * _bump(x, y, 0.0, L.nose_tip_y, 8.0, 7.0)
    d -= 2.5 * _bump(ax, y, L.nose_width + 3.0, L.nose_tip_y + 2.0, 4.0, 9.0)  # alar crease
    d -= 3.0 * _bump(ax, y, 6.5, L.nose_tip_y - 5.5, 3.5, 2.0)                 # nostrils
    # cheekbones and the hollow below them; nasolabial folds
    d += 6.0 * _bump(ax, y, L.cheek_x + 4.0, -18.0, 24.0, 16.0)
    d -= 3.0 * _bump(ax, y, L.cheek_x + 10.0, -62.0, 18.0, 20.0)
    fold = np.exp(-((ax - (L.nose_width + 4.0 + 0.45 * (L.nose_tip_y - y))) / 3.5) ** 2) \
        * smoothstep((L.nose_tip_y + 2.0 - y) / 6.0) * smoothstep((y - (L.mouth_y - 6.0)) / 8.0)
    d -= 1.8 * fold
    # philtrum and lips; the mouth line
    d += 3.0 * _bump(x, y, 0.0, (L.nose_tip_y + L.mouth_y) / 2.0 - 3.0, 14.0, 9.0)
    d += 5.0 * _bump(x, y, 0.0, L.mouth_y + L.upper_lip_ry * 0.55, L.mouth_rx * 0.85, L.upper_lip_ry * 0.8)
    d += 4.5 * _bump(x, y, 0.0, L.mouth_y - L.lower_lip_ry * 0.5, L.mouth_rx * 0.8, L.lower_lip_ry * 0.75)
    d -= 1.5 * np.exp(-((y - L.mouth_y) / 1.2) ** 2) * smoothstep((L.mouth_rx + 3.0 - ax) / 6.0)
    d -= 1.5 * _bump(ax, y, L.mouth_rx + 2.0, L.mouth_y, 3.5, 3.5)  # mouth corners
    # chin and the mentolabial sulcus
    d += 7.0 * _bump(x, y, 0.0, L.chin_y + 12.0, 20.0, 15.0)
    d -= 3.0 * _bump(x, y, 0.0, L.mouth_y - 16.0, 14.0, 4.0)
    return d


def place_on_head(x, y, layout: FaceLayout | None = None, eps: float = 0.05) -> tuple[np.ndarray, np.ndarray]:
    """3-D positions (..., 3) mm and base-surface normals (..., 3) of face coordinates (x, y)."""
    L = layout or DEFAULT_LAYOUT
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    base = _base_surface(x, y)
    dx = _base_surface(x + eps, y) - _base_surface(x - eps, y)
    dy = _base_surface(x, y + eps) - _base_surface(x, y - eps)
    nrm = np.cross(dx, dy)
    nrm /= np.linalg.norm(nrm, axis=-1, keepdims=True)
    disp = _features(x, y, L)
    return base + disp[..., None] * nrm, nrm


def make_face_mesh(resolution: int = 161, layout: FaceLayout | None = None) -> FaceMesh:
    """The procedural head as a grid mesh of ``resolution`` × ``resolution`` vertices.

    ``resolution`` ≥ 161 gives ≥ 50k triangles (2·(n−1)² triangles).
    """
    n = int(resolution)
    if n < 8 or n != resolution:
        raise ValueError(f"resolution must be an integer ≥ 8, got {resolution!r}")
    t = np.linspace(0.0, 1.0, n)
    u, v = np.meshgrid(t, t[::-1])  # row 0 = top of the head (v = 1), like the maps
    x, y = uv_to_mm(u, v)
    pos, _ = place_on_head(x, y, layout)
    idx = np.arange(n * n).reshape(n, n)
    a, b, c, d = idx[:-1, :-1], idx[:-1, 1:], idx[1:, :-1], idx[1:, 1:]
    # counter-clockwise seen from outside (+Z): top-left, bottom-left, top-right ...
    faces = np.concatenate([np.stack([a, c, b], -1).reshape(-1, 3), np.stack([b, c, d], -1).reshape(-1, 3)])
    uv = np.stack([u.ravel(), v.ravel()], axis=-1)
    return FaceMesh(pos.reshape(-1, 3).astype(np.float32), faces.astype(np.int32), uv.astype(np.float32), (n, n))


# The chart spans UV_SPAN_MM of arc at REFERENCE_RADIUS_MM: ±(UV_SPAN_MM/2)/R rad ≈ ±80.6°.
CHART_HALF_ANGLE_DEG = float(np.degrees(UV_SPAN_MM / 2 / REFERENCE_RADIUS_MM))
