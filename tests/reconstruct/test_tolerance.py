"""The cross-check's threshold: the pixel footprint's part and the calibration σ's part, on the
virtual rig's cameras (no rendering needed: the rig layout alone)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from studio.reconstruct.cameras import pairs_of
from studio.reconstruct.rectify import rectify_pair, working_centre
from studio.reconstruct.tolerance import (MATCH_ALLOWANCE_PX, agreement_thresholds, depth_per_disparity_px,
                                          surface_covariance)
from studio.reconstruct.truth_source import camera_from_virtual
from studio.synth.cameras import make_rig_layout


def _rig(width: int, height: int, sigma: dict | None = None):
    lay = make_rig_layout(width, height, 0)
    cams = {c.id: camera_from_virtual(c) for c in lay.cameras}
    if sigma:
        cams = {k: replace(c, sigma=dict(sigma)) for k, c in cams.items()}
    pairs, _ = pairs_of(cams)
    rects = {k: rectify_pair(p) for k, p in pairs.items()}
    centre = working_centre([c for p in pairs.values() for c in (p.left, p.right)])
    return pairs, rects, centre


def test_exact_cameras_allow_the_matching_part_only_and_it_scales_with_the_footprint():
    by_size = {}
    for size in ((320, 240), (960, 540), (1920, 1080)):
        pairs, rects, centre = _rig(*size)
        th = agreement_thresholds(pairs, rects, centre)
        assert len(th) == 12 and all(t.calibration == 0.0 for t in th.values())
        for (i, j), t in th.items():
            e = np.sqrt(0.5 * (depth_per_disparity_px(rects[i], centre) ** 2 + depth_per_disparity_px(rects[j], centre) ** 2))
            assert t.threshold == pytest.approx(MATCH_ALLOWANCE_PX * e)
        # z² / (f·B) at 750 mm, 110 mm baselines: the footprint z/f times z/B ≈ 7.3
        z = float(rects[1].from_rig(centre[None])[0, 2])
        assert depth_per_disparity_px(rects[1], centre) == pytest.approx(z * z / (rects[1].focal * rects[1].baseline))
        footprint = np.median([float(r.from_rig(centre[None])[0, 2]) / r.focal for r in rects.values()])
        by_size[size[0]] = (np.median([t.threshold for t in th.values()]), footprint)
    # a pixel twice as large allows twice the millimetres (tiny 1.04, demo 0.46, hd 0.23 mm per pixel)
    for a, b in ((320, 960), (960, 1920)):
        assert by_size[a][0] / by_size[b][0] == pytest.approx(by_size[a][1] / by_size[b][1], rel=0.02)
    assert 2.3 < by_size[960][0] < 2.7          # the demo preset (the fixed threshold was 2 mm)


def test_the_calibration_part_matches_monte_carlo_propagation():
    """The linearised σ of a pair's surface point along another pair's line of sight agrees with
    the spread of points triangulated (OpenCV's triangulatePoints) by the pair moved as a rigid
    body by a random pose error drawn from its cameras' σ, within 10 %; the pair's board check
    adds isotropically."""
    import cv2

    from studio.reconstruct.tolerance import PAIR_RMS_KEY

    sigma = {"rx": 1e-3, "ry": 1e-3, "rz": 5e-4, "tx": 0.4, "ty": 0.3, "tz": 1.0, "fx": 1.5, "cx": 1.5}
    pairs, rects, centre = _rig(960, 540, sigma)
    pair, other = pairs[1], pairs[2]
    cov = surface_covariance(pair, centre)
    v = centre - other.left.centre
    v /= np.linalg.norm(v)
    predicted = float(np.sqrt(v @ cov @ v))
    rng = np.random.default_rng(4)

    def projection(R, t, cam):
        return cam.K @ np.c_[R, t]

    true = [projection(c.R, c.t, c) @ np.r_[centre, 1.0] for c in (pair.left, pair.right)]
    along = []
    for _ in range(3000):
        # a rig-frame rigid error of the pair: the left camera's pose moved by its σ, the right one
        # moved with it (the pair's relative pose unchanged)
        d = {k: rng.normal(0.0, sigma[k]) for k in ("rx", "ry", "rz", "tx", "ty", "tz")}
        L = pair.left
        Rl = Rotation.from_rotvec(Rotation.from_matrix(L.R).as_rotvec() + [d["rx"], d["ry"], d["rz"]]).as_matrix()
        tl = L.t + [d["tx"], d["ty"], d["tz"]]
        M = np.eye(4)
        M[:3, :3], M[:3, 3] = L.R.T @ Rl, L.R.T @ (tl - L.t)        # rig motion: true = M · calibrated
        # pixels the true (moved) cameras see of the point; the calibrated cameras triangulate them
        uv = []
        for c in (pair.left, pair.right):
            Rt = np.c_[c.R, c.t] @ M
            p = c.K @ Rt @ np.r_[centre, 1.0]
            uv.append((p[:2] / p[2]).reshape(2, 1))
        X = cv2.triangulatePoints(projection(pair.left.R, pair.left.t, pair.left),
                                  projection(pair.right.R, pair.right.t, pair.right), uv[0], uv[1])
        along.append(float(v @ (X[:3, 0] / X[3, 0] - centre)))
    assert predicted > 0.3                     # these σ move a surface by about a millimetre
    assert np.std(along) == pytest.approx(predicted, rel=0.1)
    # the intrinsics' marginal σ are not propagated (module docstring); the board check is, isotropically
    bare = surface_covariance(replace(pair, left=replace(pair.left, sigma={"fx": 1.5, "cx": 1.5}),
                                      right=replace(pair.right, sigma={"fx": 1.5, "cx": 1.5})), centre)
    assert np.allclose(bare, 0.0)
    checked = replace(pair, left=replace(pair.left, sigma={PAIR_RMS_KEY: 0.9}), right=replace(pair.right, sigma={}))
    assert np.allclose(surface_covariance(checked, centre), np.eye(3) * 0.9 ** 2 / 3)
    # and the threshold adds it in quadrature, at 3σ, for both pairs
    th = agreement_thresholds(pairs, rects, centre)[(1, 2)]
    both = float(np.sqrt(v @ (cov + surface_covariance(other, centre)) @ v))
    assert th.calibration == pytest.approx(3.0 * both)
    assert th.threshold == pytest.approx(np.hypot(th.matching, th.calibration))
