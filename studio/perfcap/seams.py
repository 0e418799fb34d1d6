"""Seamless textures: Poisson blending across the seams between contributing camera pairs.

Each texel of a flash's texture comes from one stereo pair (:mod:`studio.perfcap.texture`); where
two pairs meet, their levels differ (view-dependent shading and specular, each camera's own gain)
and the seam shows. Following Pérez, Gangnet & Blake 2003 ("Poisson image editing", SIGGRAPH, eq. 7
with a mixed guidance field across the seam), per channel the texture ``f`` over the valid texels
minimises

    Σ_(p,q) (f_p − f_q − v_pq)²  +  ε Σ_p (f_p − s_p)²

over 4-neighbour texel pairs, in log values (the pairs differ by factors, not offsets). ``s_p`` is
the texel's own pair's log value; the guidance ``v_pq`` is that pair's own gradient where p and q
share a pair, and across a seam the mean of the two pairs' gradients (each where it sees both
texels; 0 where neither does). Without the data term the solution is defined up to a constant per
chart; with it the correction decays over ≈ 1/√ε texels from a seam (``decay_texels``), so the
interior keeps its measured values and only a band around the seams is adjusted. The sparse system
(``GᵀG + ε I``, one SuperLU factorisation for all six channels) is scipy's.

Neighbouring valid texels of the atlas always lie on one chart (xatlas packs charts ≥ 3 texels
apart), so the 4-neighbourhood in the atlas is a neighbourhood on the surface.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import splu

__all__ = ["poisson_blend", "texel_edges"]


def texel_edges(rows: np.ndarray, cols: np.ndarray, size: int) -> tuple[np.ndarray, np.ndarray]:
    """(a, b) index pairs (E,) of 4-neighbour texels among the K texels at (``rows``, ``cols``)."""
    index = np.full((size, size), -1, np.int64)
    index[rows, cols] = np.arange(len(rows))
    a = np.concatenate([index[:, :-1].ravel(), index[:-1, :].ravel()])
    b = np.concatenate([index[:, 1:].ravel(), index[1:, :].ravel()])
    ok = (a >= 0) & (b >= 0)
    return a[ok], b[ok]


def poisson_blend(samples: np.ndarray, choice: np.ndarray, edges: tuple[np.ndarray, np.ndarray], *,
                  decay_texels: float = 12.0, floor: float = 1e-4) -> np.ndarray:
    """Seam-blended texel values (K, C) float32 (module docstring).

    ``samples`` (P, K, C) every pair's linear sample of each texel (NaN where the pair does not see
    it); ``choice`` (K,) the contributing pair's index into P (−1: invalid, left NaN); ``edges``
    from :func:`texel_edges`; values below ``floor`` are clamped before the log."""
    p_count, k, c = samples.shape
    out = np.full((k, c), np.nan, np.float32)
    valid = choice >= 0
    if valid.sum() < 2:
        return out
    new = np.full(k, -1, np.int64)
    new[valid] = np.arange(int(valid.sum()))
    a, b = edges
    keep = valid[a] & valid[b]
    a, b = a[keep], b[keep]
    logs = np.log(np.maximum(np.nan_to_num(samples, nan=-1.0), floor))
    logs[~np.isfinite(samples)] = np.nan
    ca, cb = choice[a], choice[b]
    ga = logs[ca, a] - logs[ca, b]                      # (E, C) the p side's pair's own gradient
    gb = logs[cb, a] - logs[cb, b]                      # the q side's pair's (the same where ca == cb)
    both = np.stack([ga, gb])
    seen = np.isfinite(both)
    v = np.where(seen, both, 0.0).sum(axis=0) / np.maximum(seen.sum(axis=0), 1)   # 0 where neither sees both
    kv = int(valid.sum())
    e = len(a)
    g = sp.csr_matrix((np.r_[np.ones(e), -np.ones(e)], (np.r_[np.arange(e), np.arange(e)], np.r_[new[a], new[b]])),
                      shape=(e, kv))
    eps = 1.0 / float(decay_texels) ** 2
    lu = splu((g.T @ g + eps * sp.identity(kv)).tocsc())
    src = logs[choice[valid], np.flatnonzero(valid)]      # (Kv, C) the texel's own pair
    src = np.nan_to_num(src, nan=np.log(floor))
    f = lu.solve(np.asarray(g.T @ v + eps * src, np.float64))
    out[valid] = np.exp(f).astype(np.float32)
    return out
