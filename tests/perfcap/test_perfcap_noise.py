"""The per-texel noise estimate: a camera's Poisson–Gaussian model recovered from one textured frame."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from studio.perfcap.noise import estimate_noise


def _frame(a: float, b: float, seed: int, size=(270, 480)) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    h, w = size
    yy, xx = np.mgrid[:h, :w]
    base = 0.1 + 0.7 * (xx / w) * (0.5 + 0.5 * np.sin(yy / 40.0))
    detail = cv2.GaussianBlur(rng.normal(size=(h, w)).astype(np.float32), (0, 0), 3) * 0.15   # skin-like texture
    clean = np.repeat((base * (1 + detail))[..., None], 3, axis=2)
    return clean, (clean + np.sqrt(a * clean + b) * rng.normal(size=clean.shape)).astype(np.float32)


@pytest.mark.parametrize("a,b", [(3e-4, 4e-6), (1e-4, 2.5e-5)])
def test_the_noise_model_is_recovered_from_one_textured_frame(a, b):
    _, noisy = _frame(a, b, seed=1)
    m = estimate_noise(noisy)
    x = np.array([0.1, 0.3, 0.6])
    true = np.sqrt(a * x + b)
    for c in range(3):
        np.testing.assert_allclose(m.sigma(np.repeat(x[:, None], 3, axis=1))[:, c], true, rtol=0.12)


def test_the_estimate_tightens_with_a_larger_frame():
    """An estimator whose error falls as more pixels are averaged (median over seeds)."""
    a, b = 3e-4, 4e-6
    true = np.sqrt(a * 0.4 + b)
    errs = {}
    for size in ((135, 240), (540, 960)):
        e = [abs(float(estimate_noise(_frame(a, b, s, size)[1]).sigma(np.full((1, 3), 0.4))[0, 1]) / true - 1)
             for s in range(4)]
        errs[size] = np.median(e)
    assert errs[(540, 960)] < errs[(135, 240)]


def test_a_noise_free_frame_reads_little_noise():
    clean, _ = _frame(3e-4, 4e-6, seed=2)
    m = estimate_noise(clean.astype(np.float32))
    assert float(m.sigma(np.full((1, 3), 0.4))[0, 1]) < 0.003   # the texture's own residual only
