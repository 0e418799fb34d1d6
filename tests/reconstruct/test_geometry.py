"""Rectification, triangulation and the camera model against the virtual rig's true geometry."""

from __future__ import annotations

import numpy as np
import pytest

from studio.reconstruct.cameras import pairs_of
from studio.reconstruct.evaluate import true_disparity, truth_view
from studio.reconstruct.rectify import rectify_pair, working_centre
from studio.reconstruct.triangulate import disparity_to_cloud, point_map


@pytest.fixture(scope="module")
def rig(reference_source):
    cams, problems = reference_source.cameras()
    pairs, pair_problems = pairs_of(cams)
    assert not problems and not pair_problems
    return reference_source.truth, pairs


def _project_rect(rect, pts):
    X = rect.from_rig(pts)
    xl = X @ rect.P1[:, :3].T
    xr = np.c_[X, np.ones(len(X))] @ rect.P2.T
    return xl[:, :2] / xl[:, 2:], xr[:, :2] / xr[:, 2:], X[:, 2]


def test_rectified_rows_align_and_depth_round_trips(rig):
    gt, pairs = rig
    take = "neutral"
    verts = gt.vertices(take)[gt.reference_flash(take)].astype(np.float64)
    for k, pair in pairs.items():
        rect = rectify_pair(pair)
        xl, xr, z = _project_rect(rect, verts)
        assert np.abs(xl[:, 1] - xr[:, 1]).max() < 1e-6                 # epipolar lines are rows
        d = xl[:, 0] - xr[:, 0]
        assert np.allclose(rect.depth_of_disparity(d), z, atol=1e-6)     # Q / depth ↔ disparity
        assert np.allclose(rect.to_rig(rect.from_rig(verts)), verts, atol=1e-9)
        # the resampling map sends a rectified pixel to where the camera sees the same point
        inside = (xl[:, 0] > 5) & (xl[:, 1] > 5) & (xl[:, 0] < rect.size[0] - 5) & (xl[:, 1] < rect.size[1] - 5)
        i = np.flatnonzero(inside)[::500]
        import cv2

        src = np.stack([cv2.remap(rect.map_left[..., c], xl[i, 0].astype(np.float32)[None],
                                  xl[i, 1].astype(np.float32)[None], cv2.INTER_LINEAR)[0] for c in (0, 1)], -1)
        assert np.abs(src - pair.left.project(verts[i])).max() < 0.01
        assert rect.focal == pytest.approx(np.mean([pair.left.K[0, 0], pair.right.K[0, 0],
                                                    pair.left.K[1, 1], pair.right.K[1, 1]]))


def test_working_centre_is_where_the_rig_looks(rig):
    gt, pairs = rig
    centre = working_centre([c for p in pairs.values() for c in (p.left, p.right)])
    face = gt.vertices("neutral")[0].mean(axis=0)
    assert np.linalg.norm(centre - face) < 150.0  # inside the head's volume, not at a camera
    for p in pairs.values():
        assert 500 < np.linalg.norm(p.left.centre - centre) < 1000


def test_true_disparity_triangulates_onto_the_true_surface(rig):
    gt, pairs = rig
    take = "neutral"
    f = gt.reference_flash(take)
    pair = pairs[3]
    rect = rectify_pair(pair)
    tv = truth_view(gt, take, pair.left.id, f)
    d = true_disparity(rect, tv)
    conf = np.isfinite(d).astype(np.float32)
    rgb = np.ones(d.shape + (3,), np.float32)
    cloud = disparity_to_cloud(rect, d, conf, rgb, rgb * 0.5)
    assert len(cloud) > 5000
    # every point is on the true mesh surface: its depth in the left camera matches the truth map
    from studio.reconstruct.evaluate import points_depth_errors

    err, ok = points_depth_errors(cloud.points, pair.left, tv)
    assert ok.mean() > 0.5
    assert np.median(np.abs(err[ok])) < 0.01
    # normals face the clear camera; colours are carried through
    to_cam = pair.left.centre[None] - cloud.points
    assert ((cloud.normals * to_cam).sum(1) > 0).mean() > 0.98
    assert np.allclose(cloud.filtered, 0.5) and np.allclose(cloud.clear, 1.0)
    assert set(np.unique(cloud.pair)) == {3}
    pm = point_map(rect, d)
    assert np.isnan(pm[~np.isfinite(d)]).all()


def test_a_camera_without_geometry_names_its_pair(reference_source):
    cams, _ = reference_source.cameras()
    del cams["cam4"]
    pairs, problems = pairs_of(cams)
    assert sorted(pairs) == [1, 3, 4]
    assert problems == ["pair 2: no right camera with a geometric calibration (have cam3)"]
