"""One flash, four pairs, one mesh: the reconstruction pipeline (thesis §5.6).

For every pair: rectify both views (:mod:`rectify`), find the subject (:mod:`subject`), match
the clear and the filtered view (:mod:`stereo`), with the pair's disparity of the previous flash
as the prior, and triangulate a dual-colour cloud (:mod:`triangulate`). Then compare the pairs
where they overlap and drop gross outliers (:mod:`merge`), fuse the pairs' depth maps into one
surface (:mod:`fusion`) and colour its vertices from the clouds (:mod:`mesh`).

Bad input is named in :attr:`FlashResult.problems` and the rest goes on: a pair without
geometric calibration (no camera), a black or blown-out frame, a view without the subject, a
subject leaving a view (its area shrinking: reconstructed, flagged), a frame the source cannot
give (:class:`~studio.reconstruct.sources.SourceError`: a camera not synchronised), a pair whose
surface disagrees with all the others (left out of the mesh).

:class:`Reconstructor` keeps what carries from flash to flash (rectifications, the priors); it is
Qt-free and reports nothing itself — :func:`reconstruct_take` wraps it as an engine step.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from studio.reconstruct.cameras import StereoPair, pairs_of
from studio.reconstruct.cloud import DualColourCloud
from studio.reconstruct.fusion import RangeImage, extract_surface, fuse
from studio.reconstruct.merge import Agreement, cross_check
from studio.reconstruct.mesh import FlashMesh, attach_attributes, mesh_quality
from studio.reconstruct.rectify import Rectification, rectify_pair, working_centre
from studio.reconstruct.sources import FlashSource, SourceError
from studio.reconstruct.stereo import Disparity, StereoParams, match_pair
from studio.reconstruct.subject import luminance, subject_mask
from studio.reconstruct.tolerance import CALIBRATION_SIGMAS, MATCH_ALLOWANCE_PX, agreement_thresholds
from studio.reconstruct.triangulate import disparity_to_cloud

__all__ = ["ReconstructParams", "PairResult", "FlashResult", "Reconstructor"]


@dataclass(frozen=True)
class ReconstructParams:
    """Parameters of the pipeline (mm unless noted)."""

    stereo: StereoParams = field(default_factory=StereoParams)
    depth_margin_mm: float = 250.0       # searched depths: the working centre's ± this
    min_confidence: float = 0.02         # points below it are left out of the clouds
    voxel_mm: float | None = None        # fusion voxel; None: 1.6 × the pixel footprint at the centre
    truncation_mm: float = 3.0
    outlier_mm: float = 3.0
    agreement_threshold_mm: float | None = None   # None: per overlap, from the footprint and the σ (tolerance.py)
    agreement_match_px: float = MATCH_ALLOWANCE_PX
    agreement_sigmas: float = CALIBRATION_SIGMAS
    black_level: float = 0.01            # a view whose 99th percentile is below this is black
    saturated_fraction: float = 0.25     # …whose subject is above 0.98 on this share is blown out
    leaving_fraction: float = 0.7        # a view's subject below this share of its largest: leaving


@dataclass
class PairResult:
    """One pair at one flash: the disparity (full rectified grid), its cloud, timings, problems."""

    index: int
    disparity: Disparity | None
    cloud: DualColourCloud
    seconds: float
    problems: list[str] = field(default_factory=list)
    skipped: bool = False


@dataclass
class FlashResult:
    """One flash's reconstruction (see the module docstring)."""

    take: str
    flash: int
    mesh: FlashMesh
    pairs: dict[int, PairResult]
    agreement: Agreement
    quality: dict
    seconds: dict
    problems: list[str] = field(default_factory=list)

    def cloud(self) -> DualColourCloud:
        """All pairs' clouds together (after outlier removal: the points the mesh was made of)."""
        return DualColourCloud.concatenate([p.cloud for p in self.pairs.values()])

    def summary(self) -> dict:
        """Per flash: points, triangles, per-pair agreement (mm), seconds, problems (JSON-safe)."""
        return {"take": self.take, "flash": self.flash,
                "points": {str(k): len(p.cloud) for k, p in self.pairs.items()},
                "triangles": self.mesh.n_faces, "vertices": self.mesh.n_vertices,
                "agreement_mm": {str(k): (round(v, 3) if np.isfinite(v) else None)
                                 for k, v in self.agreement.per_pair.items()},
                "agreement_threshold_mm": {str(k): round(v, 3) for k, v in self.agreement.threshold.items()},
                "seconds": {k: round(v, 3) for k, v in self.seconds.items()},
                "quality": self.quality, "problems": list(self.problems)}


def _bbox(mask: np.ndarray, margin: int) -> tuple[int, int, int, int] | None:
    ys, xs = np.nonzero(mask)
    if len(ys) == 0:
        return None
    h, w = mask.shape
    return (max(int(ys.min()) - margin, 0), min(int(ys.max()) + margin + 1, h),
            max(int(xs.min()) - margin, 0), min(int(xs.max()) + margin + 1, w))


class Reconstructor:
    """Reconstructs flashes from a :class:`FlashSource` (see the module docstring)."""

    def __init__(self, source: FlashSource, params: ReconstructParams | None = None):
        self.source = source
        self.params = params or ReconstructParams()
        cams, self.camera_problems = source.cameras()
        self.pairs, pair_problems = pairs_of(cams)
        self.camera_problems = list(self.camera_problems) + pair_problems
        if not self.pairs:
            raise ValueError("no stereo pair has both cameras calibrated: " + "; ".join(self.camera_problems))
        self.rects: dict[int, Rectification] = {k: rectify_pair(p) for k, p in self.pairs.items()}
        self.centre = working_centre([c for p in self.pairs.values() for c in (p.left, p.right)])
        self._prior: dict[int, tuple[str, int, Disparity]] = {}
        self._areas: dict[tuple[str, str], int] = {}
        self.voxel = self.params.voxel_mm or self._auto_voxel()
        p = self.params
        self.tolerances = agreement_thresholds(self.pairs, self.rects, self.centre, match_px=p.agreement_match_px,
                                               n_sigma=p.agreement_sigmas)
        self.thresholds = ({ij: float(p.agreement_threshold_mm) for ij in self.tolerances}
                           if p.agreement_threshold_mm is not None else
                           {ij: t.threshold for ij, t in self.tolerances.items()})

    def _auto_voxel(self) -> float:
        fp = []
        for r in self.rects.values():
            z = float(r.from_rig(self.centre[None])[0, 2])
            fp.append(z / r.focal)
        return round(1.6 * float(np.median(fp)), 3)

    def reset(self) -> None:
        """Forget the priors and the subject's areas (a new take, or a jump in the sequence)."""
        self._prior.clear()
        self._areas.clear()

    # -- one pair ------------------------------------------------------------------------------
    def _check_view(self, take: str, lum: np.ndarray, mask: np.ndarray, valid: np.ndarray, name: str) -> list[str]:
        """Problems of one rectified view: black, blown out, no subject (fatal for the pair), or a
        subject leaving the view — its area below ``leaving_fraction`` of the largest it had in
        this take (a warning: what is left is reconstructed)."""
        p = self.params
        inside = lum[valid]
        if inside.size == 0 or float(np.percentile(inside, 99)) < p.black_level:
            return [f"{name}: black frame"]
        region = mask if mask.any() else valid
        saturated = float((lum[region] > 0.98).mean())
        if saturated > p.saturated_fraction:
            return [f"{name}: blown out ({saturated:.0%} of the {'subject' if mask.any() else 'view'} saturated)"]
        if not mask.any():
            return [f"{name}: no subject in view"]
        key = (take, name)
        area = int(mask.sum())
        largest = max(self._areas.get(key, 0), area)
        self._areas[key] = largest
        if area < p.leaving_fraction * largest:
            return [f"{name}: the subject leaves the view ({area / largest:.0%} of its largest area in this take)"]
        return []

    def _pair(self, take: str, flash: int, k: int) -> tuple[PairResult, RangeImage | None]:
        t0 = time.perf_counter()
        pair: StereoPair = self.pairs[k]
        rect = self.rects[k]
        p = self.params
        try:
            left = rect.remap(self.source.image(take, flash, pair.left.id), "left")
            right = rect.remap(self.source.image(take, flash, pair.right.id), "right")
        except SourceError as exc:  # a frame that cannot be read: name it, skip the pair
            self._prior.pop(k, None)
            return PairResult(k, None, DualColourCloud.empty(), time.perf_counter() - t0,
                              [f"pair {k}: {exc}"], True), None
        vl, vr = rect.valid("left"), rect.valid("right")
        left = np.maximum(left, 0.0)
        right = np.maximum(right, 0.0)
        ll, lr = luminance(left), luminance(right)
        ml, mr = subject_mask(ll, vl), subject_mask(lr, vr)
        problems = self._check_view(take, ll, ml, vl, f"pair {k} {pair.left.id}") + \
            self._check_view(take, lr, mr, vr, f"pair {k} {pair.right.id}")
        fatal = [m for m in problems if "leaves the view" not in m]
        if fatal:
            self._prior.pop(k, None)
            return PairResult(k, None, DualColourCloud.empty(), time.perf_counter() - t0, problems, True), None
        # work on the rows and columns the subject occupies in either view
        bl, br = _bbox(ml, 12), _bbox(mr, 12)
        y0, y1 = min(bl[0], br[0]), max(bl[1], br[1])
        x0, x1 = min(bl[2], br[2]), max(bl[3], br[3])
        if p.stereo.method == "opencv-sgbm":  # SGBM loses its first numDisparities columns: whole rows
            x0, x1 = 0, ll.shape[1]
        z0 = float(rect.from_rig(self.centre[None])[0, 2])
        dr = rect.disparity_of_depth(np.array([z0 + p.depth_margin_mm, max(z0 - p.depth_margin_mm, 50.0)]))
        prior = prior_sigma = None
        if k in self._prior and self._prior[k][0] == take and abs(self._prior[k][1] - flash) == 1:
            prior = self._prior[k][2].disparity[y0:y1, x0:x1]
            prior_sigma = self._prior[k][2].sigma[y0:y1, x0:x1]
        res = match_pair(ll[y0:y1, x0:x1], lr[y0:y1, x0:x1], ml[y0:y1, x0:x1], mr[y0:y1, x0:x1],
                         (float(dr.min()), float(dr.max())), p.stereo, prior, prior_sigma)
        h, w = ll.shape
        full = {}
        for name in ("disparity", "confidence", "sigma", "residual", "uniqueness", "lr"):
            a = getattr(res, name)
            fill = 0.0 if name == "confidence" else np.nan
            out = np.full((h, w), fill, np.float32)
            out[y0:y1, x0:x1] = a
            full[name] = out
        disp = Disparity(full["disparity"], full["confidence"], full["sigma"], full["residual"],
                         full["uniqueness"], full["lr"], res.stats)
        self._prior[k] = (take, flash, disp)
        conf = np.where(disp.confidence > p.min_confidence, disp.confidence, 0.0).astype(np.float32)
        depth = np.where(conf > 0, rect.depth_of_disparity(disp.disparity), np.nan).astype(np.float32)
        pr = PairResult(k, disp, DualColourCloud.empty(), time.perf_counter() - t0, problems)
        pr._views = (left, right)  # rectified views, kept for the cloud after outlier removal
        return pr, RangeImage(rect, depth, conf)

    # -- one flash -----------------------------------------------------------------------------
    def flash(self, take: str, flash: int, cancel=None) -> FlashResult:
        """Reconstruct one flash of a take. ``cancel()`` (optional) is called between pairs and may
        raise to stop."""
        t0 = time.perf_counter()
        p = self.params
        results: dict[int, PairResult] = {}
        ranges: dict[int, RangeImage] = {}
        problems = list(self.camera_problems)
        for k in sorted(self.pairs):
            if cancel is not None:
                cancel()
            pr, rng = self._pair(take, flash, k)
            results[k] = pr
            problems += pr.problems
            if rng is not None:
                ranges[k] = rng
        t_pairs = time.perf_counter()
        agreement = cross_check(ranges, outlier_mm=p.outlier_mm, threshold_mm=self.thresholds) \
            if len(ranges) > 1 else Agreement()
        if agreement.disagreeing and len(set(ranges) - set(agreement.disagreeing)) < 2:
            # no two pairs agree with each other: no pair is the odd one out, the rig's geometry is
            # (a tiny calibration left cameras 1–3 mm off): keep them all, and say so — dropping
            # them all left flashes with no mesh at all
            worst = max(agreement.disagreeing, key=lambda k: agreement.per_pair[k])
            problems.append(f"no two pairs agree (median |Δ| up to {agreement.per_pair[worst]:.2f} mm > "
                            f"{agreement.threshold[worst]:.2f} mm): all kept; check the geometric calibration")
            agreement.disagreeing = []
        for k in agreement.disagreeing:
            problems.append(f"pair {k}: disagrees with every overlapping pair (median |Δ| "
                            f"{agreement.per_pair[k]:.2f} mm > {agreement.threshold[k]:.2f} mm allowed): "
                            "left out of the mesh")
            ranges.pop(k)
        # clouds without the dropped outliers (their range-image weight went to 0)
        for k, pr in results.items():
            if k in ranges and pr.disparity is not None:
                left, right = pr._views
                conf = ranges[k].weight
                pr.cloud = disparity_to_cloud(self.rects[k], pr.disparity.disparity, conf, left, right)
            elif k in agreement.disagreeing:
                pr.skipped = True
            if hasattr(pr, "_views"):
                del pr._views
        cloud = DualColourCloud.concatenate([results[k].cloud for k in ranges])
        t_merge = time.perf_counter()
        if cancel is not None:
            cancel()
        if len(cloud) < 100:
            problems.append("no surface: fewer than 100 points from all pairs")
            mesh = attach_attributes(np.zeros((0, 3)), np.zeros((0, 3), int), cloud, take=take, flash=flash)
            t_fuse = t_mesh = time.perf_counter()
        else:
            vol = fuse(list(ranges.values()), cloud.points, voxel=self.voxel, truncation=p.truncation_mm)
            surf = extract_surface(vol)
            t_fuse = time.perf_counter()
            faces = surf.faces.reshape(-1, 4)[:, 1:] if surf.n_cells else np.zeros((0, 3), int)
            mesh = attach_attributes(np.asarray(surf.points), faces, cloud, take=take, flash=flash,
                                     support_mm=1.5 * self.voxel)
            t_mesh = time.perf_counter()
        mesh.meta.update({"pairs": sorted(ranges), "voxel_mm": self.voxel,
                          "agreement_mm": {str(k): (round(v, 3) if np.isfinite(v) else None)
                                           for k, v in agreement.per_pair.items()}})
        quality = mesh_quality(mesh)
        seconds = {"pairs": t_pairs - t0, "merge": t_merge - t_pairs, "fusion": t_fuse - t_merge,
                   "attributes": t_mesh - t_fuse, "total": time.perf_counter() - t0}
        seconds.update({f"pair{k}": r.seconds for k, r in results.items()})
        return FlashResult(take, flash, mesh, results, agreement, quality, seconds, problems)
