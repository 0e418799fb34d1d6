"""Compile (first run) or load the reconstruction's numba kernels on a small synthetic pair, so a
user's first flash does not wait for the compiler (called by :mod:`studio.app.warmup`)."""

from __future__ import annotations

import numpy as np


def warm_up_reconstruction() -> None:
    """Census, SGM, ZNCC costs, the TSDF and the cross-check kernels, once each."""
    import cv2

    from studio.reconstruct import sgm
    from studio.reconstruct.fusion import _integrate, _vertex_support
    from studio.reconstruct.merge import _sample_kernel
    from studio.reconstruct.stereo import StereoParams, match_pair

    rng = np.random.default_rng(0)
    left = cv2.GaussianBlur(rng.random((48, 64)).astype(np.float32), (0, 0), 1.0)
    right = np.roll(left, -3, axis=1)
    ok = np.ones(left.shape, bool)
    match_pair(left, right, ok, ok, (0.0, 8.0), StereoParams(levels=2, sgm_finest=1))
    sgm.band_costs_zncc(left, ok, right, ok, np.full(left.shape, 3, np.int32), 2, 2)
    tsdf = np.zeros((8, 8, 8), np.int16)
    w = np.zeros((8, 8, 8), np.uint8)
    _integrate(np.zeros((1, 3), np.int64), np.zeros(3), 1.0, 2.0, np.eye(3)[None], np.zeros((1, 3)),
               np.array([[10.0, 4.0, 4.0]]), np.ones(64, np.float32), np.ones(64, np.float32),
               np.zeros(1, np.int64), np.array([[8, 8]], np.int64), tsdf, w)
    _vertex_support(np.zeros((1, 3)), np.zeros(3), 1.0, w, np.zeros(1, np.uint8))
    z = np.zeros(1)
    _sample_kernel(np.ones((1, 3)), np.eye(3), np.zeros(3), 10.0, 4.0, 4.0, np.ones((8, 8)), np.ones((8, 8)), z, z.copy(), z.copy())
