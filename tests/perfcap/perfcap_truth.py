"""Performance capture against the virtual rig's truth (tests only: the pipeline never reads it).

The session's rig frame is its geometric calibration's (cam1's optical centre and axes); the truth
lives in the virtual rig's world frame. :func:`rig_to_world` fits the similarity between them on the
eight cameras' orientations and centres, the one place the two frames meet.

Vertex error: each reference vertex is tied to the *material point* of the true face under it at the
reference flash (its closest point on the true mesh, as triangle + barycentric weights); at every
later flash the same weights on the true mesh give where that point really is. ``material`` error
= ‖tracked − true material point‖ (what tracking must get right), ``surface`` error = distance from
the tracked vertex to the true surface (what a normal projection can get right).
"""

from __future__ import annotations

import numpy as np
import pyvista as pv

FIGURES: dict[str, object] = {}


def rig_to_world(session, gt) -> tuple[float, np.ndarray, np.ndarray]:
    """(s, R, t) with X_world = s · R · X_rig + t. The rotation is the mean (polar factor of the sum)
    of every camera's R_trueᵀ · R_calibrated — the calibrated orientations are good to a few
    hundredths of a degree, while a rotation fitted to the eight centres alone, a few mm apart
    from the truth over a 0.5 m rig, tilts the face by ≈ 0.5° (≈ 7 mm at 750 mm, seen in the first
    run); scale and translation then from the centres (Umeyama 1991 with R fixed)."""
    from studio.calibration.geometric import load_rig_geometry

    geo = load_rig_geometry(session, require_all=False)
    ids = sorted(geo)
    a = np.array([-geo[c].R.T @ geo[c].t for c in ids], float)
    b = np.array([gt.camera(c).centre for c in ids], float)
    m = sum(np.asarray(gt.camera(c).R, float).T @ np.asarray(geo[c].R, float) for c in ids)
    u, _, vt = np.linalg.svd(m)
    r = u @ np.diag([1, 1, np.sign(np.linalg.det(u @ vt))]) @ vt
    ma, mb = a.mean(0), b.mean(0)
    ra = (a - ma) @ r.T
    s = float((ra * (b - mb)).sum() / (ra * ra).sum())
    return s, r, mb - s * r @ ma


def to_world(x: np.ndarray, sim) -> np.ndarray:
    s, r, t = sim
    return s * np.asarray(x, float) @ r.T + t


def _truth_surface(gt, take: str, flash: int):
    v = gt.vertices(take)[flash].astype(np.float64)
    f = gt.mesh().faces.astype(np.int64)
    return v, f, pv.PolyData(v, np.hstack([np.full((len(f), 1), 3), f]).ravel())


def material_points(gt, take: str, flash: int, points_world: np.ndarray):
    """(face (N,), barycentric (N, 3), distance (N,)) of each point's closest true-surface point."""
    v, f, poly = _truth_surface(gt, take, flash)
    cell, closest = poly.find_closest_cell(points_world, return_closest_point=True)
    tri = v[f[cell]]
    e0, e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0], closest - tri[:, 0]
    d00, d01, d11 = (e0 * e0).sum(1), (e0 * e1).sum(1), (e1 * e1).sum(1)
    d20, d21 = (e2 * e0).sum(1), (e2 * e1).sum(1)
    den = d00 * d11 - d01 ** 2
    b1 = (d11 * d20 - d01 * d21) / den
    b2 = (d00 * d21 - d01 * d20) / den
    bary = np.stack([1 - b1 - b2, b1, b2], axis=1)
    return cell, bary, np.linalg.norm(closest - points_world, axis=1)


def surface_distance(gt, take: str, flash: int, points_world: np.ndarray) -> np.ndarray:
    _, _, poly = _truth_surface(gt, take, flash)
    _, closest = poly.find_closest_cell(points_world, return_closest_point=True)
    return np.linalg.norm(closest - points_world, axis=1)


def true_positions(gt, take: str, flash: int, cell: np.ndarray, bary: np.ndarray) -> np.ndarray:
    v, f, _ = _truth_surface(gt, take, flash)
    return np.einsum("kj,kjc->kc", bary, v[f[cell]])


def rms(x) -> float:
    x = np.asarray(x, float)
    return float(np.sqrt(np.mean(x ** 2)))
