"""Spectral rendering of the virtual subject into the virtual cameras (one flash, global shutter).

Per texel the skin model's reflectance (melanin, hemoglobin) is seen by each camera through its
own spectral response under the LED light: the six-primary lookup surfaces
(:class:`~studio.core.primaries.SixPrimaryModel`, built per stereo pair from the pair's two
*perturbed* responses) give the white-balanced diffuse value ρ_c of every texel for both cameras
of the pair. Per pixel the camera then sees (dichromatic model, thesis §3.3; Shafer 1985)

    I_c = k_c · (w_d · detail · ρ_c(uv) + w_s)

with ``w_d = Σ_l E_l`` the irradiance from the LED panels (Lambertian panels, inverse-square
falloff, cosine at the skin) and ``w_s = ρ_s(uv) · Σ_l E_l,raw · (n·h_l)^p`` a Blinn–Phong
specular lobe (exponent ``p`` = 40; neutral interface reflection, so it adds equally to every
channel in the white-balanced convention). Both are evaluated at the mesh's vertices (≈ 1.4 mm
apart on the procedural head) and interpolated across triangles (Gouraud shading); the
ground truth's per-pixel ``wd``/``ws`` are those interpolated values. No cast shadows or subsurface transport are
simulated (the diffuse reflectance of the skin model already integrates the subsurface light).

The eyes (not skin) get a sclera/iris/pupil colour; the open mouth's interior (mouth triangles
stretched open by the jaw) is darkened; the
background is a dim grey backdrop lit by the background panel.

Textures are prefiltered to each camera's footprint (Gaussian pyramid level nearest to the
texel-to-pixel ratio) so small maps and small images alias neither way.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass
from functools import lru_cache

import cv2
import numba
import numpy as np

from studio.core import library
from studio.core.primaries import SixPrimaryModel
from studio.synth.cameras import RigLayout, VirtualCamera
from studio.synth.face_layout import DEFAULT_LAYOUT, UV_SPAN_MM, FaceLayout, uv_to_mm
from studio.synth.face_mesh import FaceMesh
from studio.core.raster import interpolate, rasterize
from studio.synth.skin_maps import SkinMaps

__all__ = ["SubjectRenderer", "FlashImage", "lut_lookup", "BACKDROP_LINEAR", "shade", "sample_texture",
           "backdrop", "downsample", "downsample_depth", "finish_flash"]

D_REF_MM = 800.0
SPECULAR_EXPONENT = 40.0
SPECULAR_SCALE = 3.0
#: white-balanced linear value of the lit backdrop (dark grey cloth)
BACKDROP_LINEAR = 0.05


@numba.njit(cache=True, nogil=True, parallel=False)
def _lut_bilinear(mu, hv, lut, out):
    nm, nh, nc = lut.shape
    n = mu.shape[0]
    for i in range(n):
        a = min(max(mu[i], 0.0), nm - 1.000001)
        b = min(max(hv[i], 0.0), nh - 1.000001)
        ia, ib = int(a), int(b)
        fa, fb = a - ia, b - ib
        for c in range(nc):
            out[i, c] = ((1 - fa) * (1 - fb) * lut[ia, ib, c] + fa * (1 - fb) * lut[ia + 1, ib, c]
                         + (1 - fa) * fb * lut[ia, ib + 1, c] + fa * fb * lut[ia + 1, ib + 1, c])


@numba.njit(cache=True, nogil=True, parallel=True)
def _colour_kernel(mu, hemo, h_max, lut, c0, scale, eye_index, eye_w, eye_col, out):
    """Albedo of channels c0..c0+2 of the stacked LUT for every texel (one camera block)."""
    nm, nh, _ = lut.shape
    for i in numba.prange(mu.shape[0]):
        a = min(max(mu[i], 0.0), nm - 1.000001)
        hv = np.cbrt(min(max(hemo[i] / h_max, 0.0), 1.0)) * (nh - 1)  # the LUT's cube-law axis
        b = min(max(hv, 0.0), nh - 1.000001)
        ia, ib = int(a), int(b)
        fa, fb = a - ia, b - ib
        w00, w10, w01, w11 = (1 - fa) * (1 - fb), fa * (1 - fb), (1 - fa) * fb, fa * fb
        k = eye_index[i]
        e = eye_w[k] if k >= 0 else 0.0
        s = scale[i] * (1.0 - e)
        for c in range(3):
            cc = c0 + c
            v = (w00 * lut[ia, ib, cc] + w10 * lut[ia + 1, ib, cc] + w01 * lut[ia, ib + 1, cc]
                 + w11 * lut[ia + 1, ib + 1, cc])
            out[i, c] = s * v + (e * eye_col[k, cc] if k >= 0 else 0.0)


def lut_lookup(model: SixPrimaryModel, melanin: np.ndarray, hemoglobin: np.ndarray,
               lut: np.ndarray | None = None) -> np.ndarray:
    """Bilinear lookup of six-primary surfaces: (..., C) diffuse values of (melanin, hemoglobin).

    ``lut`` (Nm, Nh, C) defaults to ``model.lut``; stacked surfaces of several models sharing
    the same axes may be passed to look them up in one pass.
    """
    lut = model.lut if lut is None else lut
    nm, nh = lut.shape[:2]
    mu = model.u_from_melanin(melanin).ravel() * (nm - 1)
    hv = model.v_from_hemoglobin(hemoglobin).ravel() * (nh - 1)
    out = np.empty((mu.size, lut.shape[2]), dtype=np.float32)
    _lut_bilinear(mu.astype(np.float64), hv.astype(np.float64), np.ascontiguousarray(lut, dtype=np.float32), out)
    return out.reshape(np.shape(melanin) + (lut.shape[2],))


def sample_texture(tex: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Bilinear samples (M, C) of a texture (h, w[, C]) at UVs (M, 2).

    UV convention of :mod:`studio.synth.face_layout`: u left→right, v bottom→top, texel
    (i, j) centred at u = (j + ½)/w, v = 1 − (i + ½)/h.
    """
    h, w = tex.shape[:2]
    m = uv.shape[0]
    cols = 1024
    rows = max(1, -(-m // cols))
    mx = np.full(rows * cols, -1.0, np.float32)
    my = np.full(rows * cols, -1.0, np.float32)
    mx[:m] = uv[:, 0] * w - 0.5
    my[:m] = (1.0 - uv[:, 1]) * h - 0.5
    out = cv2.remap(np.ascontiguousarray(tex), mx.reshape(rows, cols), my.reshape(rows, cols),
                    cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    return out.reshape(rows * cols, -1)[:m]


@lru_cache(maxsize=8)
def _backdrop(h: int, w: int) -> np.ndarray:
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    r2 = ((xx - w / 2) / w) ** 2 + ((yy - h / 2) / h) ** 2
    out = (BACKDROP_LINEAR * (1.0 - 0.6 * r2)).astype(np.float32)
    out.setflags(write=False)
    return out


def backdrop(h: int, w: int) -> np.ndarray:
    """(h, w) white-balanced linear value of the lit backdrop (slightly darker at the edges);
    a shared read-only array."""
    return _backdrop(int(h), int(w))


def downsample(img: np.ndarray, factor: int) -> np.ndarray:
    """Box-filter (pixel integration) of a supersampled image: mean of factor × factor blocks."""
    if factor == 1:
        return img
    h, w = img.shape[0] // factor, img.shape[1] // factor
    if img.ndim == 2 or img.shape[2] <= 4:  # INTER_AREA at an integer factor is the block mean
        return cv2.resize(np.ascontiguousarray(img, dtype=np.float32), (w, h), interpolation=cv2.INTER_AREA)
    return img.reshape(h, factor, w, factor, *img.shape[2:]).mean(axis=(1, 3)).astype(np.float32)


def downsample_depth(depth: np.ndarray, factor: int) -> np.ndarray:
    """Depth of each pixel's area: the mean of its valid sub-samples where at least ¾ of them see
    a surface, else 0 (a silhouette pixel mixing subject and background has no single depth)."""
    if factor == 1:
        return depth
    h, w = depth.shape[0] // factor, depth.shape[1] // factor
    blocks = depth.reshape(h, factor, w, factor)
    valid = (blocks > 0).sum(axis=(1, 3))
    mean = np.where(valid > 0, blocks.sum(axis=(1, 3)) / np.maximum(valid, 1), 0.0)
    return np.where(valid * 4 >= 3 * factor * factor, mean, 0.0).astype(np.float32)


def finish_flash(image: "FlashImage", factor: int, blur_sigma: float) -> "FlashImage":
    """Integrate sub-pixels, then the lens/OLPF blur (Gaussian, σ in output pixels)."""
    lin = downsample(image.linear, factor)
    if blur_sigma > 0:
        lin = cv2.GaussianBlur(lin, (0, 0), blur_sigma, borderType=cv2.BORDER_REFLECT)
    aux = None if image.aux is None else {k: downsample(v, factor) for k, v in image.aux.items()}
    return FlashImage(lin, downsample_depth(image.depth, factor), aux)


@dataclass
class FlashImage:
    """One camera's global-shutter image of one flash."""

    linear: np.ndarray | None  # (H, W, 3) float32 camera-linear value (gains applied, no noise)
    depth: np.ndarray      # (H, W) float32 mm along the optical axis; 0 where not the subject
    aux: dict[str, np.ndarray] | None = None  # wd, ws, u, v (H, W) float32 when asked for


@numba.njit(cache=True, nogil=True)  # serial: cameras run in parallel threads
def _shade(pos, nrm, cam, lpos, lnrm, lint, d_ref, exponent, wd, lobe):
    for i in range(pos.shape[0]):
        px, py, pz = pos[i, 0], pos[i, 1], pos[i, 2]
        nx, ny, nz = nrm[i, 0], nrm[i, 1], nrm[i, 2]
        vx, vy, vz = cam[0] - px, cam[1] - py, cam[2] - pz
        vn = np.sqrt(vx * vx + vy * vy + vz * vz)
        vx, vy, vz = vx / vn, vy / vn, vz / vn
        acc_d = 0.0
        acc_s = 0.0
        for j in range(lpos.shape[0]):
            lx, ly, lz = lpos[j, 0] - px, lpos[j, 1] - py, lpos[j, 2] - pz
            d = np.sqrt(lx * lx + ly * ly + lz * lz)
            lx, ly, lz = lx / d, ly / d, lz / d
            cos_emit = -(lx * lnrm[j, 0] + ly * lnrm[j, 1] + lz * lnrm[j, 2])
            if cos_emit <= 0.0:
                continue
            ndl = nx * lx + ny * ly + nz * lz
            if ndl <= 0.0:
                continue
            e_raw = lint[j] * (d_ref / d) ** 2 * min(cos_emit, 1.0)
            acc_d += e_raw * ndl
            hx, hy, hz = lx + vx, ly + vy, lz + vz
            hn = np.sqrt(hx * hx + hy * hy + hz * hz)
            if hn > 1e-9:
                ndh = (nx * hx + ny * hy + nz * hz) / hn
                if ndh > 0.0:
                    acc_s += e_raw * ndh ** exponent
        wd[i] = acc_d
        lobe[i] = acc_s


def shade(points: np.ndarray, normals: np.ndarray, camera_centre: np.ndarray, lights) -> tuple[np.ndarray, np.ndarray]:
    """Diffuse irradiance w_d (M,) and the specular lobe sum (M,) (before ρ_s) at world points.

    ``points``, ``normals`` (M, 3) world mm / unit; ``camera_centre`` (3,) world mm. For each LED
    panel: E = intensity·(d_ref/d)²·cos θ_emit; w_d = Σ E·(n·l), lobe = scale·Σ E·(n·h)^p.
    """
    m = points.shape[0]
    wd = np.empty(m, np.float32)
    lobe = np.empty(m, np.float32)
    lpos = np.array([l.position for l in lights], np.float64).reshape(-1, 3)
    lnrm = np.array([l.normal for l in lights], np.float64).reshape(-1, 3)
    lint = np.array([l.intensity for l in lights], np.float64)
    _shade(np.ascontiguousarray(points, np.float32), np.ascontiguousarray(normals, np.float32),
           np.asarray(camera_centre, np.float64), lpos, lnrm, lint, D_REF_MM, SPECULAR_EXPONENT, wd, lobe)
    return wd, lobe * np.float32(SPECULAR_SCALE)


class SubjectRenderer:
    """Renders the virtual subject for every camera of a rig (see the module docstring).

    :meth:`render` takes the camera as given; to integrate pixels, pass ``cam.scaled(s)`` and
    :func:`finish_flash` the result.
    """

    def __init__(self, rig: RigLayout, maps: SkinMaps, mesh: FaceMesh, layout: FaceLayout | None = None):
        self.rig = rig
        self.maps = maps
        self.mesh = mesh
        self.layout = layout or DEFAULT_LAYOUT
        light = library.illuminant(rig.illuminant)
        self.pair_models: dict[int, SixPrimaryModel] = {}
        for k in sorted({c.pair for c in rig.cameras}):
            left, right = rig.pair(k)
            self.pair_models[k] = SixPrimaryModel(left.response, right.response, light,
                                                  name=f"virtual pair {k}")
        first = next(iter(self.pair_models.values()))
        self._axes_model = first
        #: (Nm, Nh, 6·pairs) stacked lookup surfaces, channel 6(k−1)+c for pair k
        self.stacked_lut = np.concatenate([m.lut for _, m in sorted(self.pair_models.items())], axis=2).astype(np.float32)
        self._eye_index, self._eye_weight, self._eye_colour = self._eyes()
        size = maps.size
        self.size = size
        # per-texel constants of the colour texture: melanin's LUT coordinate, albedo scale
        nm = self.stacked_lut.shape[0]
        self._mel_coord = (first.u_from_melanin(maps.melanin).ravel() * (nm - 1)).astype(np.float32)
        self._albedo_scale = (maps.detail * (1.0 - 0.85 * maps.regions["nostrils"])).ravel().astype(np.float32)
        self._spec_pyramid = [maps.specular.astype(np.float32)]
        self._lock = threading.Lock()
        f = mesh.faces
        self._neutral_area = self._areas(mesh.vertices, f)
        fx, fy = uv_to_mm(mesh.uv[f, 0].mean(axis=1), mesh.uv[f, 1].mean(axis=1))
        #: triangles that may open into the mouth's interior (around the mouth line)
        self._mouth_faces = ((np.abs(fy - self.layout.mouth_y) < 4.0)
                             & (np.abs(fx) < self.layout.mouth_rx + 2.0))

    @staticmethod
    def _areas(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
        v = vertices.astype(np.float64)
        return 0.5 * np.linalg.norm(np.cross(v[faces[:, 1]] - v[faces[:, 0]], v[faces[:, 2]] - v[faces[:, 0]]), axis=1)

    def cavity(self, vertices: np.ndarray) -> np.ndarray:
        """Per-triangle darkening (F,) in [0, 1]: mouth triangles stretched open show the interior."""
        stretch = self._areas(vertices, self.mesh.faces) / np.maximum(self._neutral_area, 1e-9)
        return (np.clip((stretch - 1.8) / 1.5, 0.0, 1.0) * self._mouth_faces).astype(np.float32)

    # -- textures ----------------------------------------------------------------------------
    def _eyes(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The eyes, sparsely: per-texel index (size²,) int32 into (weight (E,), colour (E, 6·pairs))
        for the E texels the eye mask touches (−1 elsewhere)."""
        size = self.maps.size
        w_all = self.maps.regions["eyes"].ravel()
        idx = np.flatnonzero(w_all > 0)
        index = np.full(size * size, -1, np.int32)
        index[idx] = np.arange(idx.size, dtype=np.int32)
        i, j = np.divmod(idx, size)
        x, y = uv_to_mm((j + 0.5) / size, 1.0 - (i + 0.5) / size)
        L = self.layout
        r = np.hypot(np.abs(x) - L.eye_x, y - L.eye_y)
        iris = np.clip((5.8 - r) / 0.5 + 0.5, 0, 1)[:, None]
        pupil = np.clip((2.2 - r) / 0.4 + 0.5, 0, 1)[:, None]
        n_ch = self.stacked_lut.shape[2]
        sclera = np.full(n_ch, 0.32, np.float32)
        iris_col = lut_lookup(self._axes_model, np.array([0.22]), np.array([0.004]), self.stacked_lut)[0] * 1.4
        col = (sclera[None, :] * (1 - iris) + iris_col[None, :] * iris) * (1 - 0.95 * pupil)
        return index, w_all[idx].astype(np.float32), np.ascontiguousarray(col, np.float32)

    @staticmethod
    def block(cam: VirtualCamera) -> int:
        """Index of a camera's 3-channel block in :meth:`colour_texture`: 2·(pair − 1) + side."""
        return 2 * (cam.pair - 1) + (0 if cam.side == "left" else 1)

    def colour_texture(self, hemoglobin: np.ndarray, block: int) -> np.ndarray:
        """White-balanced diffuse albedo (size, size, 3) of one camera block (:meth:`block`) for a
        hemoglobin map, detail applied."""
        size = self.size
        out = np.empty((size * size, 3), np.float32)
        _colour_kernel(self._mel_coord, np.ascontiguousarray(hemoglobin, np.float32).ravel(),
                       np.float32(self._axes_model.hemoglobin_max), self.stacked_lut, 3 * int(block),
                       self._albedo_scale, self._eye_index, self._eye_weight, self._eye_colour, out)
        return out.reshape(size, size, 3)

    def camera_textures(self, hemoglobin: np.ndarray, cameras: list[VirtualCamera]) -> dict[str, np.ndarray]:
        """Each camera's albedo prefiltered to its footprint (pass supersampled cameras).

        Blocks are computed one at a time and reduced at once, so only one full-size block is
        ever held (memory stays ≈ size²·12 bytes whatever the rig).
        """
        out: dict[str, np.ndarray] = {}
        by_block: dict[int, list[VirtualCamera]] = {}
        for cam in cameras:
            by_block.setdefault(self.block(cam), []).append(cam)
        for b, cams in sorted(by_block.items()):
            levels = sorted({self.texture_level(c) for c in cams})
            chain = [self.colour_texture(hemoglobin, b)]
            kept: dict[int, np.ndarray] = {}
            for level in range(levels[-1] + 1):
                if level > 0:
                    chain = [cv2.pyrDown(chain[0])]
                if level in levels:
                    kept[level] = chain[0]
            for c in cams:
                out[c.id] = kept[self.texture_level(c)]
        return out

    def texture_level(self, cam: VirtualCamera) -> int:
        """Pyramid level matching ``cam``'s pixel footprint (pass the supersampled camera)."""
        return self._level(cam)

    def _level(self, cam: VirtualCamera) -> int:
        """Pyramid level whose texel best matches the camera's pixel footprint on the face."""
        dist = float(np.linalg.norm(cam.centre - np.array([0.0, -30.0, 90.0])))
        mm_per_px = dist / cam.K[1, 1]
        ratio = mm_per_px / (UV_SPAN_MM / self.size)
        return int(max(0, np.floor(np.log2(max(ratio, 1e-6)) + 0.25)))

    # -- one camera --------------------------------------------------------------------------
    def render(self, cam: VirtualCamera, vertices: np.ndarray, normals: np.ndarray,
               texture: np.ndarray, cavity: np.ndarray | None = None,
               want_aux: bool = False) -> FlashImage:
        """Render one camera's global-shutter image of the subject at one instant.

        ``texture`` is this camera's entry of :meth:`camera_textures`; ``vertices``/``normals``
        (N, 3) world mm of the mesh at that instant; ``cavity`` (F,) from :meth:`cavity`.
        """
        H, W = cam.height, cam.width
        px, z = cam.project(vertices)
        tri, b0, b1, zbuf = rasterize(px, z, self.mesh.faces, W, H)
        mask = tri >= 0
        # shading per vertex (the mesh is ≈ 1.4 mm fine), interpolated per pixel (Gouraud)
        wd_v, lobe_v = shade(vertices, normals, cam.centre, self.rig.lights)
        attrs = np.concatenate([self.mesh.uv, wd_v[:, None], lobe_v[:, None]], axis=1)
        per_px = interpolate(attrs, self.mesh.faces, tri, b0, b1, mask)
        uv, wd, lobe = per_px[:, :2], per_px[:, 2], per_px[:, 3]
        level = self.texture_level(cam)
        rho = sample_texture(texture, uv)
        with self._lock:  # cameras render in parallel threads
            while len(self._spec_pyramid) <= level:
                self._spec_pyramid.append(cv2.pyrDown(self._spec_pyramid[-1]))
            spec = self._spec_pyramid[level]
        rho_s = sample_texture(spec, uv)[:, 0]
        ws = rho_s * lobe
        if cavity is not None and cavity.any():
            dark = cavity[tri[mask]]
            rho = rho * (1.0 - 0.92 * dark)[:, None]
            ws = ws * (1.0 - dark)
        img = np.empty((H, W, 3), np.float32)
        img[...] = backdrop(H, W)[..., None]
        img[mask] = wd[:, None] * rho + ws[:, None]
        img *= cam.gains.astype(np.float32)[None, None, :]
        depth = np.where(mask, zbuf, 0.0).astype(np.float32)
        aux = None
        if want_aux:
            aux = {}
            for name, vals in (("wd", wd), ("ws", ws), ("u", uv[:, 0]), ("v", uv[:, 1])):
                a = np.zeros((H, W), np.float32)
                a[mask] = vals
                aux[name] = a
        return FlashImage(img, depth, aux)
