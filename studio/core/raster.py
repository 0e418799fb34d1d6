"""A z-buffered triangle rasteriser (numba): the virtual cameras' renderer (studio.synth), the
performance-capture textures' UV atlas and visibility (studio.perfcap), the reconstruction's evaluation.

Vertices are given already projected — pixel coordinates *with* the camera's lens distortion
applied (:func:`cv2.projectPoints`) and their camera-space depth — so straight edges in the world
become the curved edges a real lens images. Triangles are a few pixels across, so interpolating
linearly inside each projected triangle is exact to well below a hundredth of a pixel.

Pixel centres are at integer coordinates (OpenCV's convention): pixel (row i, column j) samples
the point (x = j, y = i).

Outputs per pixel: the nearest triangle's index (−1 where none), perspective-correct barycentric
weights of its first two vertices, and the depth z (mm along the optical axis; ``inf`` where none).
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["rasterize", "interpolate"]


@numba.njit(cache=True, nogil=True)
def _raster(px, py, z, faces, width, height, cull_back, tri, b0, b1, zbuf):
    n_f = faces.shape[0]
    for f in range(n_f):
        i0, i1, i2 = faces[f, 0], faces[f, 1], faces[f, 2]
        z0, z1, z2 = z[i0], z[i1], z[i2]
        if z0 <= 1e-3 or z1 <= 1e-3 or z2 <= 1e-3:
            continue
        x0, y0 = px[i0], py[i0]
        x1, y1 = px[i1], py[i1]
        x2, y2 = px[i2], py[i2]
        area = (x1 - x0) * (y2 - y0) - (x2 - x0) * (y1 - y0)
        if area == 0.0:
            continue
        # image y points down, so a face counter-clockwise in the world seen from the camera
        # has negative area here
        if cull_back and area > 0.0:
            continue
        xmin = max(int(np.ceil(min(x0, min(x1, x2)))), 0)
        xmax = min(int(np.floor(max(x0, max(x1, x2)))), width - 1)
        ymin = max(int(np.ceil(min(y0, min(y1, y2)))), 0)
        ymax = min(int(np.floor(max(y0, max(y1, y2)))), height - 1)
        if xmin > xmax or ymin > ymax:
            continue
        inv_area = 1.0 / area
        iz0, iz1, iz2 = 1.0 / z0, 1.0 / z1, 1.0 / z2
        for yy in range(ymin, ymax + 1):
            fy = float(yy)
            for xx in range(xmin, xmax + 1):
                fx = float(xx)
                w0 = ((x1 - fx) * (y2 - fy) - (x2 - fx) * (y1 - fy)) * inv_area
                w1 = ((x2 - fx) * (y0 - fy) - (x0 - fx) * (y2 - fy)) * inv_area
                w2 = 1.0 - w0 - w1
                if w0 < -1e-9 or w1 < -1e-9 or w2 < -1e-9:
                    continue
                izp = w0 * iz0 + w1 * iz1 + w2 * iz2
                zp = 1.0 / izp
                if zp < zbuf[yy, xx]:
                    zbuf[yy, xx] = zp
                    tri[yy, xx] = f
                    b0[yy, xx] = w0 * iz0 * zp
                    b1[yy, xx] = w1 * iz1 * zp


def rasterize(pixels: np.ndarray, depth: np.ndarray, faces: np.ndarray, width: int, height: int,
              cull_back: bool = True):
    """Rasterise triangles.

    Parameters
    ----------
    pixels : (N, 2) projected vertex positions (x, y) in pixels.
    depth : (N,) camera-space z of each vertex (mm, > 0 in front of the camera).
    faces : (F, 3) vertex indices, counter-clockwise seen from the front.
    width, height : image size.
    cull_back : skip triangles seen from behind.

    Returns
    -------
    tri (H, W) int32, b0, b1 (H, W) float32 barycentric weights of vertices 0 and 1,
    zbuf (H, W) float32 depth (inf where no triangle).
    """
    px = np.ascontiguousarray(pixels[:, 0], dtype=np.float64)
    py = np.ascontiguousarray(pixels[:, 1], dtype=np.float64)
    z = np.ascontiguousarray(depth, dtype=np.float64)
    tri = np.full((height, width), -1, dtype=np.int32)
    b0 = np.zeros((height, width), dtype=np.float32)
    b1 = np.zeros((height, width), dtype=np.float32)
    zbuf = np.full((height, width), np.inf, dtype=np.float32)
    _raster(px, py, z, np.ascontiguousarray(faces, dtype=np.int64), int(width), int(height),
            bool(cull_back), tri, b0, b1, zbuf)
    return tri, b0, b1, zbuf


@numba.njit(cache=True, nogil=True)  # serial: cameras run in parallel threads
def _interp(attr, faces, tri, w0, w1, out):
    for i in range(tri.shape[0]):
        f = tri[i]
        a, b, c = faces[f, 0], faces[f, 1], faces[f, 2]
        u, v = w0[i], w1[i]
        w = 1.0 - u - v
        for k in range(attr.shape[1]):
            out[i, k] = u * attr[a, k] + v * attr[b, k] + w * attr[c, k]


def interpolate(attr: np.ndarray, faces: np.ndarray, tri: np.ndarray, b0: np.ndarray,
                b1: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
    """Per-pixel values (M, C) float32 of a per-vertex attribute (N, C) at the covered pixels.

    ``mask`` (H, W) bool selects the pixels (default: every pixel with a triangle); the result
    follows ``mask``'s row-major order.
    """
    m = tri >= 0 if mask is None else mask
    a = np.asarray(attr, dtype=np.float32)
    a = a[:, None] if a.ndim == 1 else a
    t = tri[m]
    out = np.empty((t.size, a.shape[1]), np.float32)
    _interp(np.ascontiguousarray(a), np.ascontiguousarray(faces, dtype=np.int32), t, b0[m], b1[m], out)
    return out
