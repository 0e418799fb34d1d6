"""Two textures per flash in the shared atlas: clear (left cameras) and filtered (right cameras).

Per texel (its 3D point and normal on the tracked mesh, :mod:`studio.perfcap.atlas`) and per
camera: the point is projected with the calibrated model (distortion included,
:meth:`studio.reconstruct.cameras.Camera.project`); it is *visible* when it lies inside the image
and no nearer surface covers it — the tracked mesh rasterised into that camera
(:func:`studio.core.raster.rasterize`, a z-buffer) is within ``depth_tolerance_mm`` of the point's
own depth; its *score* is cos θ = n · (camera centre − p)/‖·‖ (foreshortening: the thesis's
"camera that sees it best"). A pair's score is the lower of its two cameras' (both must see the
texel: the chromophore stage needs the six primaries of one pair). Each texel takes its colour
from the best pair (``contribution`` = pair index), both textures from the same pair;
bilinear samples of the linear, white-balanced images (the chromophore core's pixel convention,
:mod:`studio.core.primaries`).

Temporal consistency: a texel keeps the pair it had at the previous flash (``previous``) as long as
that pair still sees it (cos θ ≥ ``min_cos``) and scores within ``hysteresis`` of the best — so a
face that does not move keeps every texel's camera, and a texel changes camera only when another
is clearly better (the choice does not flip back and forth on noise, which is what makes
per-frame texturing flicker).

Seams (``seams``): ``"poisson"`` (default) blends the contributing pairs across their seams in the
gradient domain (:func:`studio.perfcap.seams.poisson_blend`; Pérez et al. 2003); ``"feather"``
(the first slice) blends a second pair scoring within ``feather`` of the best with a weight falling
linearly to 0 at that gap. Either way :meth:`FlashTextures.six` — what the chromophore maps invert —
is each texel's own pair's samples: a pair's six-primary model holds for its own cameras' values,
not for a blend. Texels no pair sees at cos θ ≥ ``min_cos`` are invalid (NaN).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from studio.core.raster import rasterize
from studio.perfcap.atlas import TexelSampler
from studio.reconstruct.cameras import Camera, pairs_of

__all__ = ["TextureParams", "FlashTextures", "texture_flash", "bilinear"]


@dataclass(frozen=True)
class TextureParams:
    min_cos: float = 0.3              # cos 72.5°: grazing views are blurred and shaded by the rim
    feather: float = 0.1              # score gap (cos θ) over which a second pair fades out
    depth_tolerance_mm: float = 2.0   # z-buffer test: well above the tracked mesh's interpolation error
    border_px: float = 2.0            # keep the bilinear footprint inside the image
    seams: str = "poisson"            # "poisson" | "feather"
    hysteresis: float = 0.1           # cos θ a new pair must beat the previous flash's pair by
    poisson_decay_texels: float = 12.0  # the Poisson correction's reach from a seam (texels)


@dataclass
class FlashTextures:
    """``clear``, ``filtered`` (S, S, 3) float32 linear (NaN where invalid); ``contribution``
    (S, S) int16 best pair (−1 invalid); ``score`` (S, S) float32 its cos θ; ``valid`` (S, S) bool;
    ``pair_cameras`` pair → (clear id, filtered id); ``own`` (S, S, 6) the contributing pair's own
    six samples (None: the textures are them); ``noise`` (S, S, 6) their 1σ sensor noise, linear
    units (:mod:`studio.perfcap.noise`, each camera's model from its own frame); ``noise_models``
    camera id → :class:`~studio.perfcap.noise.NoiseModel`."""

    clear: np.ndarray
    filtered: np.ndarray
    contribution: np.ndarray
    score: np.ndarray
    valid: np.ndarray
    pair_cameras: dict
    own: np.ndarray | None = None
    noise: np.ndarray | None = None
    noise_models: dict | None = None

    def six(self) -> np.ndarray:
        """(S, S, 6) the six primaries per texel (clear RGB, filtered RGB) as the contributing pair
        saw them (module docstring: what its model inverts)."""
        if self.own is not None:
            return self.own
        return np.concatenate([self.clear, self.filtered], axis=-1)

    def summary(self) -> dict:
        c = self.contribution[self.valid]
        return {"valid_texels": int(self.valid.sum()),
                "texels_per_pair": {int(k): int((c == k).sum()) for k in sorted(self.pair_cameras)}}


def bilinear(image: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """(K, C) bilinear samples of ``image`` (H, W, C) at pixel coordinates (pixel centres at
    integers); coordinates must lie within [0, W−1] × [0, H−1]."""
    h, w = image.shape[:2]
    x0 = np.clip(np.floor(x).astype(np.int64), 0, w - 2)
    y0 = np.clip(np.floor(y).astype(np.int64), 0, h - 2)
    fx, fy = (x - x0)[:, None], (y - y0)[:, None]
    im = np.asarray(image, np.float32)
    return ((1 - fy) * ((1 - fx) * im[y0, x0] + fx * im[y0, x0 + 1])
            + fy * ((1 - fx) * im[y0 + 1, x0] + fx * im[y0 + 1, x0 + 1])).astype(np.float32)


def _camera_view(cam: Camera, vertices: np.ndarray, faces: np.ndarray, points: np.ndarray, normals: np.ndarray,
                 p: TextureParams):
    """(pixel coordinates (K, 2), score (K,), visible (K,)) of the texel points in ``cam``."""
    zv = cam.to_camera(vertices)[:, 2]
    _, _, _, zbuf = rasterize(cam.project(vertices), zv, faces, cam.width, cam.height, cull_back=False)
    px = cam.project(points)
    z = cam.to_camera(points)[:, 2]
    b = p.border_px
    inside = (px[:, 0] >= b) & (px[:, 0] <= cam.width - 1 - b) & (px[:, 1] >= b) & (px[:, 1] <= cam.height - 1 - b) & (z > 0)
    xi = np.clip(np.rint(px[:, 0]).astype(np.int64), 0, cam.width - 1)
    yi = np.clip(np.rint(px[:, 1]).astype(np.int64), 0, cam.height - 1)
    visible = inside & (z <= zbuf[yi, xi] + p.depth_tolerance_mm)
    view = cam.centre[None, :] - points
    view /= np.linalg.norm(view, axis=1, keepdims=True)
    score = np.einsum("ij,ij->i", normals, view)
    return px, score, visible


def texture_flash(sampler: TexelSampler, vertices: np.ndarray, cameras: dict[str, Camera],
                  images: dict[str, np.ndarray], params: TextureParams | None = None,
                  previous: np.ndarray | None = None) -> FlashTextures:
    """Both textures of one flash (module docstring). ``vertices`` (N, 3) the tracked mesh (rig mm),
    ``images`` camera id → (H, W, 3) linear RGB of the flash (a camera missing from it is skipped),
    ``previous`` (S, S) the previous flash's ``contribution`` (None: a take's first flash)."""
    p = params or TextureParams()
    if p.seams not in ("poisson", "feather"):
        raise ValueError(f"unknown seam treatment {p.seams!r}; one of: poisson, feather")
    pts, nrm = sampler.points(vertices)
    k = len(pts)
    from studio.perfcap.noise import estimate_noise

    pairs, _ = pairs_of({c: cam for c, cam in cameras.items() if c in images})
    noise_models = {c: estimate_noise(images[c]) for pr in pairs.values() for c in (pr.left.id, pr.right.id)}
    scores, clear, filt, pair_ids, sig = [], [], [], [], []
    for idx, pair in pairs.items():
        views = [_camera_view(cam, vertices, sampler.faces, pts, nrm, p) for cam in (pair.left, pair.right)]
        ok = views[0][2] & views[1][2]
        s = np.where(ok, np.minimum(views[0][1], views[1][1]), -np.inf)
        cl, fi = np.full((k, 3), np.nan, np.float32), np.full((k, 3), np.nan, np.float32)
        if ok.any():
            cl[ok] = bilinear(images[pair.left.id], views[0][0][ok, 0], views[0][0][ok, 1])
            fi[ok] = bilinear(images[pair.right.id], views[1][0][ok, 0], views[1][0][ok, 1])
        scores.append(s)
        clear.append(cl)
        filt.append(fi)
        sig.append(np.concatenate([noise_models[pair.left.id].sigma(cl), noise_models[pair.right.id].sigma(fi)], axis=1))
        pair_ids.append(idx)
    if not pair_ids:
        raise ValueError("no complete camera pair with an image for this flash")
    S = np.stack(scores)                                  # (P, K)
    best = np.argmax(S, axis=0)
    best_score = S[best, np.arange(k)]
    valid = best_score >= p.min_cos
    if previous is not None:                              # hysteresis: keep last flash's pair
        ids = np.asarray(pair_ids)
        prev = np.asarray(previous)[sampler.rows, sampler.cols]
        pos = np.searchsorted(ids, prev).clip(0, len(ids) - 1)
        known = (prev >= 0) & (ids[pos] == prev)
        prev_score = np.where(known, S[pos, np.arange(k)], -np.inf)
        keep = known & (prev_score >= p.min_cos) & (prev_score >= best_score - p.hysteresis)
        best = np.where(keep, pos, best)
        best_score = S[best, np.arange(k)]
    contribution = np.where(valid, np.asarray(pair_ids)[best], -1).astype(np.int16)
    noise = np.full((k, 6), np.nan, np.float32)
    noise[valid] = np.stack(sig)[best[valid], np.flatnonzero(valid)]
    noise = sampler.image(noise)
    if p.seams == "poisson":
        from studio.perfcap.seams import poisson_blend, texel_edges

        samples = np.concatenate([np.stack(clear), np.stack(filt)], axis=-1)       # (P, K, 6)
        choice = np.where(valid, best, -1)
        own = np.full((k, 6), np.nan, np.float32)
        own[valid] = samples[best[valid], np.flatnonzero(valid)]
        blended = poisson_blend(samples, choice, texel_edges(sampler.rows, sampler.cols, sampler.size),
                                decay_texels=p.poisson_decay_texels)
        return FlashTextures(sampler.image(blended[:, :3]), sampler.image(blended[:, 3:]),
                             sampler.image(contribution, fill=-1).astype(np.int16),
                             sampler.image(np.where(valid, best_score, np.nan).astype(np.float32)),
                             sampler.image(valid, fill=False),
                             {i: (pairs[i].left.id, pairs[i].right.id) for i in pair_ids}, sampler.image(own),
                             noise, noise_models)
    seen = np.isfinite(S) & (S >= p.min_cos)
    gap = np.where(seen, best_score[None, :] - np.where(seen, S, 0.0), np.inf)
    w = np.clip(1.0 - gap / p.feather, 0.0, 1.0)
    w[:, ~valid] = 0.0
    wsum = np.maximum(w.sum(axis=0), 1e-12)[:, None]
    c_tex = np.nansum(np.stack(clear) * w[:, :, None], axis=0) / wsum
    f_tex = np.nansum(np.stack(filt) * w[:, :, None], axis=0) / wsum
    c_tex[~valid] = np.nan
    f_tex[~valid] = np.nan
    return FlashTextures(sampler.image(c_tex.astype(np.float32)), sampler.image(f_tex.astype(np.float32)),
                         sampler.image(contribution, fill=-1).astype(np.int16),
                         sampler.image(np.where(valid, best_score, np.nan).astype(np.float32)),
                         sampler.image(valid, fill=False),
                         {i: (pairs[i].left.id, pairs[i].right.id) for i in pair_ids}, None, noise, noise_models)
