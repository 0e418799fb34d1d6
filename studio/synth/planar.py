"""Flat textured targets — colour charts, the calibration board — posed in the rig and rendered.

A target is a rectangle ``width_mm × height_mm`` in its own frame (x right, y up, z = its front
normal, origin at its centre) placed in the world by ``pose = (R, t)``: ``x_world = R·x_obj + t``.
It is tessellated into a fine grid so the cameras' lens distortion bends its edges, lit by the
rig's panels (Lambertian; the target's reflectance texture is given per camera in the
white-balanced convention) and rendered through :func:`studio.core.raster.rasterize`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from studio.synth.cameras import VirtualCamera
from studio.core.raster import interpolate, rasterize
from studio.synth.render import FlashImage, backdrop, sample_texture, shade

__all__ = ["PlanarTarget", "rotation_xyz"]


def rotation_xyz(rx_deg: float, ry_deg: float, rz_deg: float) -> np.ndarray:
    """Rotation matrix R = Rz·Ry·Rx of angles in degrees."""
    rx, ry, rz = np.radians([rx_deg, ry_deg, rz_deg])
    cx, sx, cy, sy, cz, sz = np.cos(rx), np.sin(rx), np.cos(ry), np.sin(ry), np.cos(rz), np.sin(rz)
    return (np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]]) @ np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
            @ np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]]))


@dataclass
class PlanarTarget:
    width_mm: float
    height_mm: float
    grid: int = 48

    def __post_init__(self) -> None:
        n = self.grid
        t = np.linspace(0.0, 1.0, n)
        u, v = np.meshgrid(t, t[::-1])
        self.uv = np.stack([u.ravel(), v.ravel()], axis=1).astype(np.float32)
        self.local = np.stack([(u.ravel() - 0.5) * self.width_mm, (v.ravel() - 0.5) * self.height_mm,
                               np.zeros(n * n)], axis=1)
        idx = np.arange(n * n).reshape(n, n)
        a, b, c, d = idx[:-1, :-1], idx[:-1, 1:], idx[1:, :-1], idx[1:, 1:]
        self.faces = np.concatenate([np.stack([a, c, b], -1).reshape(-1, 3),
                                     np.stack([b, c, d], -1).reshape(-1, 3)]).astype(np.int32)

    def world(self, pose: tuple[np.ndarray, np.ndarray], local_points: np.ndarray | None = None) -> np.ndarray:
        """World positions of target points (default: its grid vertices) in mm."""
        R, t = pose
        pts = self.local if local_points is None else np.asarray(local_points, float)
        return pts @ np.asarray(R).T + np.asarray(t)

    def render(self, cam: VirtualCamera, pose, texture: np.ndarray, lights, want_aux: bool = False,
               background: np.ndarray | None = None) -> FlashImage:
        """Camera-linear image (gains applied) of the lit target over the backdrop.

        ``texture`` (h, w, 3) white-balanced reflectance seen by this camera; row 0 = top edge.
        ``background`` (H, W, 3) white-balanced linear image behind it (default: the backdrop).
        """
        H, W = cam.height, cam.width
        verts = self.world(pose)
        px, z = cam.project(verts)
        tri, b0, b1, zbuf = rasterize(px, z, self.faces, W, H)
        mask = tri >= 0
        img = np.empty((H, W, 3), np.float32)
        img[...] = backdrop(H, W)[..., None] if background is None else background
        depth = np.zeros((H, W), np.float32)
        aux = None
        if mask.any():
            uv = interpolate(self.uv, self.faces, tri, b0, b1, mask)
            pos = interpolate(verts, self.faces, tri, b0, b1, mask)
            normal = (np.asarray(pose[0]) @ np.array([0.0, 0.0, 1.0])).astype(np.float32)
            nrm = np.broadcast_to(normal, pos.shape).astype(np.float32)
            wd, _ = shade(pos, nrm, cam.centre, lights)
            rho = sample_texture(texture.astype(np.float32), uv)
            img[mask] = wd[:, None] * rho
            depth[mask] = zbuf[mask]
            if want_aux:
                aux = {"wd": np.where(mask, 0, 0).astype(np.float32)}
                aux["wd"][mask] = wd
        img *= cam.gains.astype(np.float32)[None, None, :]
        return FlashImage(img, depth, aux)
