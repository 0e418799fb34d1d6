"""Merging the pairs' depth maps into one surface: volumetric depth-map fusion.

Each pair's result is a range image (a depth per rectified-left pixel, with a confidence). They
are fused the way Curless & Levoy (1996, "A volumetric method for building complex models from
range images", SIGGRAPH) fuse range scans: every voxel near the surface gets, from each pair that
sees it, the signed distance to that pair's surface along its line of sight (positive in front),
truncated to ±τ and weighted by the pair's confidence there; the surface is the zero set of the
weighted mean, extracted with VTK's flying edges (Schroeder et al. 2015). Where two pairs
overlap, the surface is their confidence-weighted average; a point that one pair puts in front of
where another sees the surface is outvoted rather than kept.

Only voxels near the surface are evaluated (blocks of 8³ voxels that hold a point, and their
neighbours); the volume is dense in memory (int16 distance + uint8 weight: 3 bytes a voxel).

We write this ourselves rather than use VTK's point-cloud ``vtkSignedDistance``: on a demo
flash (0.42 M points, 0.5 mm voxels) that filter took 32 s against a ≤ 10 s budget for the whole
flash, and it ignores the lines of sight the range images carry. Open3D's TSDF integration would
do, but it is a 400 MB dependency (environment notes).
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np
from scipy import ndimage

from studio.reconstruct.rectify import Rectification

__all__ = ["RangeImage", "FusedVolume", "fuse", "extract_surface", "BLOCK"]

BLOCK = 8


@dataclass
class RangeImage:
    """One pair's depth map in its rectified-left camera: ``depth`` (H, W) float32 mm along the
    rectified optical axis (NaN = none), ``weight`` (H, W) float32 ≥ 0, and the projection."""

    rect: Rectification
    depth: np.ndarray
    weight: np.ndarray

    def camera(self) -> tuple[np.ndarray, np.ndarray, float, float, float]:
        """(R (3, 3), t (3,), f, cx, cy): rig → rectified-left coordinates and the pinhole."""
        left = self.rect.pair.left
        R = self.rect.R1 @ left.R
        t = self.rect.R1 @ left.t
        return R, t, self.rect.focal, float(self.rect.P1[0, 2]), float(self.rect.P1[1, 2])


@dataclass
class FusedVolume:
    """``tsdf`` (nz, ny, nx) int16 (±32767 = ±τ), ``weight`` (nz, ny, nx) uint8, ``origin`` (3,) mm
    of voxel (0, 0, 0), ``voxel`` mm, ``truncation`` τ mm."""

    tsdf: np.ndarray
    weight: np.ndarray
    origin: np.ndarray
    voxel: float
    truncation: float


@numba.njit(cache=True, parallel=True, nogil=True)
def _integrate(blocks, origin, voxel, tau, Rs, ts, cams, depths, weights, offsets, shapes, tsdf, wout):
    nb = blocks.shape[0]
    npair = Rs.shape[0]
    for bi in numba.prange(nb):
        bz, by, bx = blocks[bi, 0], blocks[bi, 1], blocks[bi, 2]
        for dz in range(8):
            iz = bz * 8 + dz
            if iz >= tsdf.shape[0]:
                continue
            for dy in range(8):
                iy = by * 8 + dy
                if iy >= tsdf.shape[1]:
                    continue
                for dx in range(8):
                    ix = bx * 8 + dx
                    if ix >= tsdf.shape[2]:
                        continue
                    X = origin[0] + ix * voxel
                    Y = origin[1] + iy * voxel
                    Z = origin[2] + iz * voxel
                    acc = 0.0
                    wacc = 0.0
                    for k in range(npair):
                        xc = Rs[k, 0, 0] * X + Rs[k, 0, 1] * Y + Rs[k, 0, 2] * Z + ts[k, 0]
                        yc = Rs[k, 1, 0] * X + Rs[k, 1, 1] * Y + Rs[k, 1, 2] * Z + ts[k, 1]
                        zc = Rs[k, 2, 0] * X + Rs[k, 2, 1] * Y + Rs[k, 2, 2] * Z + ts[k, 2]
                        if zc <= 1.0:
                            continue
                        u = cams[k, 0] * xc / zc + cams[k, 1]
                        v = cams[k, 0] * yc / zc + cams[k, 2]
                        h, w = shapes[k, 0], shapes[k, 1]
                        u0 = int(np.floor(u))
                        v0 = int(np.floor(v))
                        if u0 < 0 or v0 < 0 or u0 >= w - 1 or v0 >= h - 1:
                            continue
                        fu = u - u0
                        fv = v - v0
                        base = offsets[k]
                        i00 = base + v0 * w + u0
                        d00, d01 = depths[i00], depths[i00 + 1]
                        d10, d11 = depths[i00 + w], depths[i00 + w + 1]
                        if not (d00 > 0 and d01 > 0 and d10 > 0 and d11 > 0):
                            continue
                        dm = (1 - fv) * ((1 - fu) * d00 + fu * d01) + fv * ((1 - fu) * d10 + fu * d11)
                        # depth maps are continuous on a face; a jump between neighbouring pixels
                        # larger than τ plus a steep slope's share (4 pixel footprints) is an
                        # occluding edge, where interpolating would invent a surface
                        lo = min(min(d00, d01), min(d10, d11))
                        hi = max(max(d00, d01), max(d10, d11))
                        if hi - lo > tau + 4.0 * zc / cams[k, 0]:
                            continue
                        sdf = dm - zc
                        if sdf < -tau:
                            continue  # behind the surface this pair sees: occluded from it
                        wm = ((1 - fv) * ((1 - fu) * weights[i00] + fu * weights[i00 + 1])
                              + fv * ((1 - fu) * weights[i00 + w] + fu * weights[i00 + w + 1]))
                        if wm <= 0:
                            continue
                        s = sdf if sdf < tau else tau
                        acc += wm * s
                        wacc += wm
                    if wacc > 0:
                        val = acc / wacc / tau
                        tsdf[iz, iy, ix] = np.int16(max(-1.0, min(1.0, val)) * 32767)
                        wq = int(wacc * 64.0 + 0.5)
                        wout[iz, iy, ix] = np.uint8(min(max(wq, 1), 255))


def fuse(ranges: list[RangeImage], points: np.ndarray, voxel: float = 0.5, truncation: float = 2.0,
         margin: float = 4.0) -> FusedVolume:
    """Fuse range images over the voxels near ``points`` (N, 3) rig mm (their union cloud).

    ``voxel`` mm; ``truncation`` τ mm, at least 2.5 voxels (distances beyond ±τ are clipped; a voxel
    more than τ behind a pair's surface gets nothing from that pair).
    """
    pts = np.asarray(points, np.float64)
    if len(pts) == 0 or not ranges:
        raise ValueError("nothing to fuse: no points")
    truncation = max(float(truncation), 2.5 * float(voxel))  # the band must span a few voxels
    lo = pts.min(axis=0) - margin
    hi = pts.max(axis=0) + margin
    dims = np.ceil((hi - lo) / voxel).astype(np.int64) + 1       # (nx, ny, nz)
    tsdf = np.full((dims[2], dims[1], dims[0]), 32767, np.int16)
    wout = np.zeros((dims[2], dims[1], dims[0]), np.uint8)
    # blocks holding points, grown by the truncation distance
    nblk = (np.array([dims[2], dims[1], dims[0]]) + BLOCK - 1) // BLOCK
    ijk = np.floor((pts - lo) / voxel).astype(np.int64)[:, ::-1] // BLOCK     # (z, y, x)
    occupied = np.zeros(tuple(nblk), bool)
    occupied[ijk[:, 0], ijk[:, 1], ijk[:, 2]] = True
    reach = int(np.ceil(truncation / voxel / BLOCK))
    occupied = ndimage.binary_dilation(occupied, structure=np.ones((3, 3, 3), bool), iterations=reach)
    blk = np.argwhere(occupied)
    Rs = np.zeros((len(ranges), 3, 3))
    ts = np.zeros((len(ranges), 3))
    cams = np.zeros((len(ranges), 3))
    shapes = np.zeros((len(ranges), 2), np.int64)
    offsets = np.zeros(len(ranges), np.int64)
    dflat, wflat = [], []
    off = 0
    for k, r in enumerate(ranges):
        R, t, f, cx, cy = r.camera()
        Rs[k], ts[k], cams[k] = R, t, (f, cx, cy)
        shapes[k] = r.depth.shape
        offsets[k] = off
        dflat.append(np.where(np.isfinite(r.depth), r.depth, -1.0).astype(np.float32).ravel())
        wflat.append(np.where(np.isfinite(r.depth), r.weight, 0.0).astype(np.float32).ravel())
        off += r.depth.size
    _integrate(blk.astype(np.int64), lo, float(voxel), float(truncation), Rs, ts, cams,
               np.concatenate(dflat), np.concatenate(wflat), offsets, shapes, tsdf, wout)
    return FusedVolume(tsdf, wout, lo, float(voxel), float(truncation))


@numba.njit(cache=True, parallel=True, nogil=True)
def _vertex_support(pts, origin, voxel, weight, out):
    nz, ny, nx = weight.shape
    for i in numba.prange(pts.shape[0]):
        gx = (pts[i, 0] - origin[0]) / voxel
        gy = (pts[i, 1] - origin[1]) / voxel
        gz = (pts[i, 2] - origin[2]) / voxel
        x0 = min(max(int(np.floor(gx)), 0), nx - 2)
        y0 = min(max(int(np.floor(gy)), 0), ny - 2)
        z0 = min(max(int(np.floor(gz)), 0), nz - 2)
        m = 255
        for dz in range(2):
            for dy in range(2):
                for dx in range(2):
                    w = weight[z0 + dz, y0 + dy, x0 + dx]
                    if w < m:
                        m = w
        out[i] = m


def extract_surface(vol: FusedVolume, min_weight: float = 0.05):
    """The zero set of a fused volume as a :class:`pyvista.PolyData` (triangles, mm).

    Triangles touching a cell with a corner no pair observed (weight below ``min_weight``) are
    dropped: the boundary between the far side of the truncation band and the unobserved volume
    is a zero crossing of the stored values, not a surface.
    """
    import pyvista as pv

    nz, ny, nx = vol.tsdf.shape
    grid = pv.ImageData(dimensions=(nx, ny, nz), spacing=(vol.voxel,) * 3, origin=tuple(vol.origin))
    grid.point_data["tsdf"] = vol.tsdf.ravel()
    mesh = grid.contour([0.0], scalars="tsdf", method="flying_edges", compute_normals=False,
                        compute_scalars=False)
    if mesh.n_points == 0:
        return mesh
    pts = np.asarray(mesh.points, np.float64)
    sup = np.empty(len(pts), np.uint8)
    _vertex_support(pts, vol.origin, vol.voxel, vol.weight, sup)
    bad = sup < max(int(min_weight * 64), 1)
    faces = mesh.faces.reshape(-1, 4)[:, 1:] if mesh.n_cells else np.zeros((0, 3), int)
    keep = ~bad[faces].any(axis=1)
    out = pv.PolyData(pts, np.c_[np.full(keep.sum(), 3), faces[keep]].ravel())
    return out.clean()
