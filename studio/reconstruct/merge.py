"""How the four pairs' surfaces agree where they overlap, and which points to drop before fusion.

Each pair's points are projected into every other pair's range image (its rectified-left
camera) and compared, along that camera's line of sight, with the depth that pair measured
there. Over the overlap this gives, per ordered pair (i, j), the median signed difference (a
calibration health figure: a pair whose extrinsics are off shows a consistent offset against
all its neighbours) and the median absolute difference (agreement).

Outliers: a point is dropped when it lies more than ``outlier_mm`` in front of a surface that
another pair measured there with at least the same confidence — in space that pair saw empty, so
one of the two is wrong and the less confident loses. A point more than ``outlier_mm`` but less
than ``occlusion_mm`` behind it is as suspect (further behind, it may just be hidden from that
pair: the far cheek behind the nose) but may be all there is of that spot: its weight is cut to
``behind_weight``. Dropping only the front ones would push the fused surface back (measured:
+0.3 mm mean on the demo rig). This is the free-space reasoning that volumetric fusion does softly, made hard
for gross errors so that they cannot drag the weighted mean.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numba
import numpy as np

from studio.reconstruct.fusion import RangeImage

__all__ = ["PairAgreement", "Agreement", "cross_check", "AGREEMENT_THRESHOLD_MM"]

#: The fixed threshold (mm) used when no per-pair thresholds are given. The pipeline derives them
#: from the pixel footprint and the calibration's σ instead (:mod:`studio.reconstruct.tolerance`);
#: this is what that gives at the demo preset with exact cameras (0.75 px · 3.34 mm/px ≈ 2.5 mm).
AGREEMENT_THRESHOLD_MM = 2.5


@dataclass
class PairAgreement:
    """Pair ``i``'s points against pair ``j``'s surface: ``n`` compared points, ``median`` signed
    and ``mad`` (median absolute) difference in mm (i's depth minus j's, along j's lines of sight)."""

    i: int
    j: int
    n: int
    median: float
    mad: float


@dataclass
class Agreement:
    """All ordered pairs' agreement, the per-pair summary and the pairs that disagree."""

    pairs: list[PairAgreement] = field(default_factory=list)
    per_pair: dict[int, float] = field(default_factory=dict)       # median |Δ| over all overlaps, mm
    disagreeing: list[int] = field(default_factory=list)
    dropped: dict[int, int] = field(default_factory=dict)          # outlier pixels dropped per pair
    threshold: dict[int, float] = field(default_factory=dict)      # median threshold over its overlaps, mm

    def to_dict(self) -> dict:
        return {"pairs": [vars(p) for p in self.pairs], "per_pair": {str(k): v for k, v in self.per_pair.items()},
                "disagreeing": list(self.disagreeing), "dropped": {str(k): v for k, v in self.dropped.items()},
                "threshold": {str(k): v for k, v in self.threshold.items()}}


@numba.njit(cache=True, parallel=True, nogil=True)
def _sample_kernel(pts, R, t, f, cx, cy, depth, weight, z_out, d_out, w_out):
    h, w = depth.shape
    for i in numba.prange(pts.shape[0]):
        X, Y, Z = pts[i, 0], pts[i, 1], pts[i, 2]
        xc = R[0, 0] * X + R[0, 1] * Y + R[0, 2] * Z + t[0]
        yc = R[1, 0] * X + R[1, 1] * Y + R[1, 2] * Z + t[1]
        zc = R[2, 0] * X + R[2, 1] * Y + R[2, 2] * Z + t[2]
        z_out[i] = zc
        d_out[i] = np.nan
        w_out[i] = 0.0
        if zc <= 1.0:
            continue
        u = f * xc / zc + cx
        v = f * yc / zc + cy
        if not (u >= 0 and v >= 0 and u < w - 1 and v < h - 1):
            continue
        u0, v0 = int(u), int(v)
        fu, fv = u - u0, v - v0
        d00, d01, d10, d11 = depth[v0, u0], depth[v0, u0 + 1], depth[v0 + 1, u0], depth[v0 + 1, u0 + 1]
        dm = (1 - fv) * ((1 - fu) * d00 + fu * d01) + fv * ((1 - fu) * d10 + fu * d11)
        if np.isfinite(dm):
            d_out[i] = dm
            w_out[i] = ((1 - fv) * ((1 - fu) * weight[v0, u0] + fu * weight[v0, u0 + 1])
                        + fv * ((1 - fu) * weight[v0 + 1, u0] + fu * weight[v0 + 1, u0 + 1]))


def _sample_depth(r: RangeImage, pts: np.ndarray):
    """Depth and weight of range image ``r`` along the lines of sight of rig points (N, 3): (z of
    the points in r's camera, r's bilinear depth there or NaN, r's weight there)."""
    R, t, f, cx, cy = r.camera()
    n = len(pts)
    z, d, w = np.empty(n), np.empty(n), np.empty(n)
    _sample_kernel(np.ascontiguousarray(pts, np.float64), R, t, float(f), float(cx), float(cy),
                   np.ascontiguousarray(r.depth, np.float64), np.ascontiguousarray(r.weight, np.float64), z, d, w)
    return z, d, w


def cross_check(ranges: dict[int, RangeImage], *, outlier_mm: float = 3.0, occlusion_mm: float = 10.0,
                behind_weight: float = 0.25, threshold_mm: float | dict = AGREEMENT_THRESHOLD_MM,
                agreement_window_mm: float = 100.0, min_overlap: int = 500, stride: int = 2) -> Agreement:
    """Measure every pair against every other and drop gross outliers (in place: their weight → 0).

    ``stride`` subsamples the pixels used for the agreement figures (every point is checked for
    outliers). A pair is *disagreeing* when it overlaps at least one other pair by ``min_overlap``
    points and, against every pair it overlaps, its median signed Δ or its median |Δ| exceeds
    the threshold of that overlap — ``threshold_mm`` in mm, one for all, or a dict (i, j) → mm
    (:func:`studio.reconstruct.tolerance.agreement_thresholds`); its points neither go into the
    mesh nor judge the other pairs' points.
    """
    def limit(i: int, j: int) -> float:
        return float(threshold_mm[(i, j)]) if isinstance(threshold_mm, dict) else float(threshold_mm)

    out = Agreement()
    pts_of = {}
    for k, r in ranges.items():
        ys, xs = np.nonzero(np.isfinite(r.depth) & (r.weight > 0))
        z = r.depth[ys, xs].astype(np.float64)
        f, cx, cy = r.rect.focal, r.rect.P1[0, 2], r.rect.P1[1, 2]
        X = np.stack([(xs - cx) * z / f, (ys - cy) * z / f, z], 1)
        pts_of[k] = (ys, xs, r.rect.to_rig(X), r.weight[ys, xs])
    compared: dict[tuple[int, int], tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
    mads: dict[int, list[tuple[int, float, float]]] = {k: [] for k in ranges}
    for i, (ys, xs, X, wi) in pts_of.items():
        for j, rj in ranges.items():
            if j == i or len(X) == 0:
                continue
            z, dj, wj = _sample_depth(rj, X)
            seen = np.isfinite(dj)
            diff = z - dj
            compared[(i, j)] = (seen, diff, wj)
            # agreement over the overlap: the median |Δ| of the points within 4·outlier_mm (the
            # figure); the median signed Δ within agreement_window_mm (a calibration error moves a
            # whole surface by millimetres to centimetres; beyond the window it is another part of
            # the head or the background)
            near = seen & (np.abs(diff) <= 4 * outlier_mm)
            wide = seen & (np.abs(diff) <= agreement_window_mm)
            idx = np.nonzero(wide)[0][::stride]
            if idx.size >= min_overlap:
                med = float(np.median(diff[idx]))
                inner = np.nonzero(near)[0][::stride]
                mad = float(np.median(np.abs(diff[inner]))) if inner.size else float("inf")
                out.pairs.append(PairAgreement(int(i), int(j), int(idx.size), med, mad))
                mads[i].append((j, mad, med))
    for k, lst in mads.items():
        if lst:
            out.per_pair[k] = float(np.median([m for _, m, _ in lst]))
            out.threshold[k] = float(np.median([limit(k, j) for j, _, _ in lst]))
            if all(abs(med) > limit(k, j) or m > limit(k, j) for j, m, med in lst):
                out.disagreeing.append(int(k))
    # outliers, judged only against the pairs that agree with the others
    for i, (ys, xs, _, wi) in pts_of.items():
        drop = np.zeros(len(ys), bool)
        behind_any = np.zeros(len(ys), bool)
        if i not in out.disagreeing:
            for j in ranges:
                if j == i or j in out.disagreeing or (i, j) not in compared:
                    continue
                seen, diff, wj = compared[(i, j)]
                # in front of j's surface: in space that j saw empty (dropped); a little behind
                # it: suspect (down-weighted); far behind: possibly hidden from j (kept)
                drop |= seen & (wj >= wi) & (diff < -outlier_mm)
                behind_any |= seen & (wj >= wi) & (diff > outlier_mm) & (diff < occlusion_mm)
        out.dropped[i] = int(drop.sum())
        ranges[i].weight[ys[drop], xs[drop]] = 0.0
        b = behind_any & ~drop
        ranges[i].weight[ys[b], xs[b]] *= behind_weight
    return out
