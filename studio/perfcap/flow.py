"""Tracking by optical flow: the reference topology carried from flash to flash by what the cameras
see move, held to each flash's own surface, anchored to the reference against drift.

Per flash ``f`` (issue 11 §1; Beeler et al. 2011, "High-quality passive facial performance capture
using anchor frames", SIGGRAPH, §4–5):

1. **Flow per camera.** For every camera, dense optical flow from the previous flash's assembled
   frame to this flash's (OpenCV DIS, Kroeger et al. 2016, on the linear frames' luminance encoded
   with a 1/2.2 gamma into 8 bits: the flow's photometric constancy then holds roughly uniformly in
   shadows and highlights), forward and backward. A tracked vertex ``x`` visible in the camera
   (z-buffer of the previous mesh, cos θ ≥ ``min_cos``: :func:`studio.perfcap.texture._camera_view`)
   projects to ``u``; its measurement is ``u' = u + F(u)``, kept where the backward flow returns
   within ``fb_max_px`` (forward–backward consistency) and the luminance at ``u'`` matches ``u``'s
   within ``max_photometric`` (occlusion, a blink, a highlight).
2. **Anchors.** The same, from the reference flash's frames (the neutral take's) to this flash's,
   with the reference vertices as ``x``: where that direct flow passes both checks it replaces the
   sequential measurement of that vertex in that camera (it carries no accumulated drift). Beeler et
   al. choose whole frames that look like the reference; here the choice is per vertex and camera —
   the regions that look like the reference are registered to it directly, the rest follow the
   chain — and the flash's ``anchored`` share says how much of it was. A flash with ≥
   ``anchor_frame`` of its vertices anchored is an anchor frame in the summary.
3. **Fusion and regularisation.** The new vertices ``X`` minimise (all terms in mm²)

       Σ_(i,c) w_ic ‖s_ic (P_c(x_i) − u'_ic)‖²  +  μ Σ_i g_i (m_i·(x_i − q_i))²  +  λ ‖L (X − X_prev)‖²

   with ``P_c`` the calibrated projection (distortion included), ``s_ic = z_ic / f_c`` mm per pixel at
   the vertex's depth (so pixel residuals become mm on the surface), ``w_ic`` = cos θ, the second
   term the point-to-plane distance to the flash's merged mesh (nearest vertex ``q_i``, normal
   ``m_i``; gated ``g_i`` within ``surface_gate_mm`` — the per-flash geometry the flow is held to),
   ``λ ‖L (X − X_prev)‖²`` written in the membrane form ``λ Σ_edges ‖d_i − d_j‖²`` of the
   displacement ``d`` (the reference's edges; Sorkine 2006). Gauss–Newton:
   ``P_c`` linearised at the current estimate (Jacobian by central differences, 0.01 mm), the 3N×3N
   sparse normal equations (symmetric positive definite) solved by conjugate gradients with a
   block-Jacobi preconditioner (each vertex's 3×3 diagonal block inverted), ``iterations`` times —
   SuperLU on the bi-Laplacian of a 26 k-vertex reference filled in for minutes. Two cameras of a pair see every
   vertex from 15–30° apart, so flow alone fixes all three coordinates; the surface term tightens
   the depth, the Laplacian fills vertices no camera measured (they follow their neighbours).
4. **Failure.** A flash where fewer than ``min_tracked`` of the vertices got any measurement (the
   face left the views, a fast turn beyond the flow's reach) is flagged by the caller and the next
   flash restarts from the reference (it is then registered by the anchors alone); nothing already
   tracked is changed.

Units: vertices rig mm; pixels of the calibrated cameras; flow in pixels.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import cg

from studio.perfcap.texture import TextureParams, _camera_view, bilinear
from studio.perfcap.track import uniform_laplacian
from studio.reconstruct.cameras import Camera
from studio.reconstruct.mesh import FlashMesh, vertex_normals

__all__ = ["FlowParams", "FlowTrackResult", "FlowTracker", "flow_image"]

_PRESETS = {"ultrafast": cv2.DISOPTICAL_FLOW_PRESET_ULTRAFAST, "fast": cv2.DISOPTICAL_FLOW_PRESET_FAST,
            "medium": cv2.DISOPTICAL_FLOW_PRESET_MEDIUM}


@dataclass(frozen=True)
class FlowParams:
    preset: str = "medium"            # OpenCV DIS preset (patch 8 px, stride 3, 5 variational iterations)
    finest_scale: int = 0             # 0: flow at full resolution (the preset's 1 is half: 2× coarser)
    fb_max_px: float = 0.75           # forward–backward round trip, px
    max_photometric: float = 0.08     # |Δ gamma-encoded luminance| (0–1) between u and u'
    min_cos: float = 0.3              # grazing views: the flow smears across the silhouette
    depth_tolerance_mm: float = 2.0   # z-buffer visibility test
    surface_weight: float = 0.5       # μ, against the flow terms' cos θ ≈ 0.7–1 per camera
    surface_gate_mm: float = 3.0      # nearest flash vertex farther than this: not this surface
    smoothness: float = 2.0           # λ, dimensionless (unit-weight Laplacian rows)
    iterations: int = 2
    anchor_frame: float = 0.5         # share of vertices anchored that makes a flash an anchor frame


@dataclass
class FlowTrackResult:
    """``vertices`` (N, 3) rig mm; ``matched`` (N,) bool vertices with at least one flow measurement
    (sequential or anchor); ``anchored`` (N,) bool with at least one anchor measurement;
    ``residual_mm`` (N,) distance to the flash's surface (NaN beyond the gate); ``cameras`` (N,)
    measurements per vertex; ``reprojection_px`` median flow residual after the solve."""

    vertices: np.ndarray
    matched: np.ndarray
    anchored: np.ndarray
    residual_mm: np.ndarray
    cameras: np.ndarray
    reprojection_px: float
    anchor_frame: bool

    def summary(self) -> dict:
        r = self.residual_mm[np.isfinite(self.residual_mm)]
        return {"tracker": "flow", "matched": float(self.matched.mean()), "anchored": float(self.anchored.mean()),
                "anchor_frame": bool(self.anchor_frame),
                "cameras_per_vertex_median": float(np.median(self.cameras)),
                "surface_rms_mm": float(np.sqrt(np.mean(r ** 2))) if r.size else None,
                "reprojection_median_px": self.reprojection_px}


def flow_image(linear: np.ndarray) -> np.ndarray:
    """(H, W) uint8: Rec. 709 luminance of a linear RGB frame (H, W, 3), clipped to [0, 1] and
    encoded with a 1/2.2 gamma (DIS takes 8-bit grey)."""
    y = np.asarray(linear, np.float32) @ np.array([0.2126, 0.7152, 0.0722], np.float32)
    y = np.nan_to_num(y, nan=0.0)
    return np.rint(255.0 * np.clip(y, 0.0, 1.0) ** (1 / 2.2)).astype(np.uint8)


@dataclass
class _Measurements:
    """Flow targets: ``vertex`` (K,), ``camera`` (K,) index into the tracker's camera list,
    ``target`` (K, 2) px, ``weight`` (K,)."""

    vertex: np.ndarray
    camera: np.ndarray
    target: np.ndarray
    weight: np.ndarray


class FlowTracker:
    """Tracks one reference topology (``faces``, N vertices) through a take (module docstring).

    ``cameras`` the calibrated cameras; ``reference_vertices`` (N, 3) and ``reference_images``
    camera id → (H, W, 3) linear frame of the reference flash (the anchors)."""

    def __init__(self, faces: np.ndarray, cameras: dict[str, Camera], reference_vertices: np.ndarray,
                 reference_images: dict[str, np.ndarray], params: FlowParams | None = None):
        self.p = params or FlowParams()
        if self.p.preset not in _PRESETS:
            raise ValueError(f"unknown DIS preset {self.p.preset!r}; one of {', '.join(_PRESETS)}")
        self.faces = np.asarray(faces, np.int32)
        self.ids = sorted(cameras)
        self.cams = [cameras[c] for c in self.ids]
        self.x_ref = np.asarray(reference_vertices, np.float64)
        self.n = len(self.x_ref)
        # membrane energy of the displacement, Σ_edges ‖d_i − d_j‖² = dᵀ (D − A) d: the graph
        # Laplacian itself (symmetric, 7 nonzeros a row) rather than LᵀL, whose bi-Laplacian
        # conditioning kept conjugate gradients from converging on a 26 k-vertex reference
        lap = uniform_laplacian(self.n, self.faces)
        deg = (lap.diagonal() > 0).astype(float)
        adj = sp.diags(deg) - lap                              # D⁻¹A (rows of the edges)
        a = (adj > 0).astype(float)
        graph = (sp.diags(np.asarray(a.sum(axis=1)).ravel()) - a).tocsr()
        self._reg = sp.kron(graph, sp.identity(3), format="csr")
        self._reg_diag = graph.diagonal()
        self._view = TextureParams(min_cos=self.p.min_cos, depth_tolerance_mm=self.p.depth_tolerance_mm)
        self._ref_grey = {c: flow_image(im) for c, im in reference_images.items() if c in cameras}
        self._ref_views = self._views(self.x_ref, self._ref_grey)
        self._dis = None

    # -- flow ------------------------------------------------------------------------------
    def _flow(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        if self._dis is None:
            self._dis = cv2.DISOpticalFlow_create(_PRESETS[self.p.preset])
            self._dis.setFinestScale(int(self.p.finest_scale))
        return self._dis.calc(a, b, None)

    def _views(self, x: np.ndarray, grey: dict[str, np.ndarray]) -> dict[int, tuple]:
        """camera index → (visible vertex indices, their pixels (K, 2), cos θ (K,))."""
        nrm = vertex_normals(x, self.faces).astype(np.float64)
        out = {}
        for k, (cid, cam) in enumerate(zip(self.ids, self.cams)):
            if cid not in grey:
                continue
            px, score, visible = _camera_view(cam, x, self.faces, x, nrm, self._view)
            sel = np.flatnonzero(visible & (score >= self.p.min_cos))
            out[k] = (sel, px[sel], score[sel])
        return out

    def _measure(self, views: dict[int, tuple], src: dict[str, np.ndarray], dst: dict[str, np.ndarray]) -> _Measurements:
        p = self.p
        vs, cs, ts, ws = [], [], [], []
        for k, (sel, u, score) in views.items():
            cid = self.ids[k]
            if cid not in dst or cid not in src or not len(sel):
                continue
            a, b = src[cid], dst[cid]
            fwd, bwd = self._flow(a, b), self._flow(b, a)
            h, w = a.shape
            u1 = u + bilinear(fwd, u[:, 0], u[:, 1])
            inside = (u1[:, 0] >= 1) & (u1[:, 0] <= w - 2) & (u1[:, 1] >= 1) & (u1[:, 1] <= h - 2)
            u1c = np.stack([np.clip(u1[:, 0], 0, w - 1), np.clip(u1[:, 1], 0, h - 1)], axis=1)
            back = u1c + bilinear(bwd, u1c[:, 0], u1c[:, 1])
            fb = np.linalg.norm(back - u, axis=1)
            ga = bilinear(a[..., None].astype(np.float32), u[:, 0], u[:, 1])[:, 0] / 255.0
            gb = bilinear(b[..., None].astype(np.float32), u1c[:, 0], u1c[:, 1])[:, 0] / 255.0
            ok = inside & (fb <= p.fb_max_px) & (np.abs(ga - gb) <= p.max_photometric)
            vs.append(sel[ok])
            cs.append(np.full(int(ok.sum()), k, np.int32))
            ts.append(u1[ok])
            ws.append(score[ok])
        if not vs:
            return _Measurements(np.zeros(0, np.int64), np.zeros(0, np.int32), np.zeros((0, 2)), np.zeros(0))
        return _Measurements(np.concatenate(vs), np.concatenate(cs), np.concatenate(ts), np.concatenate(ws))

    # -- the solve ---------------------------------------------------------------------------
    def _flow_terms(self, x: np.ndarray, m: _Measurements):
        """Per-vertex normal-equation blocks (N, 3, 3), right-hand sides (N, 3) and residuals (K,) px."""
        a = np.zeros((self.n, 3, 3))
        b = np.zeros((self.n, 3))
        res = np.zeros(len(m.vertex))
        h = 0.01  # mm, central differences of the projection
        for k, cam in enumerate(self.cams):
            sel = np.flatnonzero(m.camera == k)
            if not len(sel):
                continue
            vi = m.vertex[sel]
            xv = x[vi]
            u = cam.project(xv)
            jac = np.empty((len(vi), 2, 3))
            for d in range(3):
                e = np.zeros(3)
                e[d] = h
                jac[:, :, d] = (cam.project(xv + e) - cam.project(xv - e)) / (2 * h)
            scale = cam.to_camera(xv)[:, 2] / float(cam.K[0, 0])    # mm per px at the vertex's depth
            r = m.target[sel] - u
            res[sel] = np.linalg.norm(r, axis=1)
            w = (m.weight[sel] * scale ** 2)[:, None, None]
            jt = np.transpose(jac, (0, 2, 1))
            np.add.at(a, vi, w * (jt @ jac))
            np.add.at(b, vi, (w * (jt @ r[:, :, None]))[:, :, 0])
        return a, b, res

    def _surface_terms(self, x: np.ndarray, surf):
        nearest_d, idx = surf.tree.query(x)
        m = surf.m[idx]
        g = nearest_d <= self.p.surface_gate_mm
        r = np.einsum("ij,ij->i", m, surf.v[idx] - x)   # signed distance to the plane, mm
        w = self.p.surface_weight * g.astype(float)
        a = w[:, None, None] * np.einsum("ij,ik->ijk", m, m)
        b = (w * r)[:, None] * m
        return a, b, np.where(g, np.abs(r), np.nan)

    def _solve(self, x0: np.ndarray, x_prev: np.ndarray, m: _Measurements, surf) -> tuple[np.ndarray, np.ndarray, float]:
        x = x0.copy()
        lam = float(self.p.smoothness)
        n = self.n
        # block (i, r, c) of the per-vertex 3×3 blocks → entry (3i + r, 3i + c)
        rows = np.repeat(np.arange(3 * n), 3)
        cols = (3 * np.repeat(np.arange(n), 9) + np.tile(np.arange(3), 3 * n))
        eye = np.eye(3)[None]
        for _ in range(max(1, self.p.iterations)):
            af, bf, _ = self._flow_terms(x, m)
            asf, bsf, _ = self._surface_terms(x, surf) if surf is not None else (0.0, 0.0, None)
            blocks = af + asf
            rhs = (bf + bsf).ravel() - lam * (self._reg @ (x - x_prev).ravel())
            # ε keeps the system definite where a whole component has no measurement (it stays put)
            a = sp.csr_matrix((blocks.ravel(), (rows, cols)), shape=(3 * n, 3 * n)) + lam * self._reg \
                + 1e-6 * sp.identity(3 * n, format="csr")
            diag = blocks + (lam * self._reg_diag + 1e-6)[:, None, None] * eye
            pre = sp.csr_matrix((np.linalg.inv(diag).ravel(), (rows, cols)), shape=(3 * n, 3 * n))
            step, _ = cg(a, rhs, rtol=1e-7, maxiter=2000, M=pre)
            x = x + step.reshape(-1, 3)
        _, _, res = self._flow_terms(x, m)
        residual = self._surface_terms(x, surf)[2] if surf is not None else np.full(self.n, np.nan)
        return x, residual, float(np.median(res)) if res.size else float("nan")

    def track(self, previous: np.ndarray | None, previous_images: dict[str, np.ndarray] | None,
              images: dict[str, np.ndarray], mesh: FlashMesh | None) -> FlowTrackResult:
        """The reference's vertices at this flash. ``previous`` (N, 3) and ``previous_images`` the
        last tracked flash (None: start from the reference — a take's first flash, or after a
        flagged one); ``images`` camera id → (H, W, 3) linear frame of this flash; ``mesh`` its
        merged surface (None: flow alone)."""
        from studio.perfcap.track import _Surface

        grey = {c: flow_image(im) for c, im in images.items() if c in self.ids}
        anchor = self._measure(self._ref_views, self._ref_grey, grey)
        if previous is None or previous_images is None:
            x_prev, m = self.x_ref, anchor
        else:
            x_prev = np.asarray(previous, np.float64)
            prev_grey = {c: flow_image(im) for c, im in previous_images.items() if c in self.ids}
            seq = self._measure(self._views(x_prev, prev_grey), prev_grey, grey)
            m = _merge(seq, anchor, self.n)
        surf = _Surface(mesh) if mesh is not None and len(mesh.vertices) else None
        x, residual, reproj = self._solve(x_prev, x_prev, m, surf)
        cams = np.bincount(m.vertex, minlength=self.n)
        anchored = np.bincount(anchor.vertex, minlength=self.n) > 0
        return FlowTrackResult(x, cams > 0, anchored, residual, cams, reproj,
                               bool(anchored.mean() >= self.p.anchor_frame))


def _merge(seq: _Measurements, anchor: _Measurements, n: int) -> _Measurements:
    """Sequential measurements, each (vertex, camera) replaced by its anchor where there is one."""
    key_a = anchor.vertex.astype(np.int64) * 64 + anchor.camera
    key_s = seq.vertex.astype(np.int64) * 64 + seq.camera
    keep = ~np.isin(key_s, key_a)
    return _Measurements(np.concatenate([seq.vertex[keep], anchor.vertex]),
                         np.concatenate([seq.camera[keep], anchor.camera]),
                         np.concatenate([seq.target[keep], anchor.target]),
                         np.concatenate([seq.weight[keep], anchor.weight]))
