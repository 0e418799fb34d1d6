"""Per-texel noise: each camera's noise level as a function of its linear value, from its own frame.

A camera sensor's noise is Poisson–Gaussian: ``σ²(x) = a·x + b`` in linear units (shot noise
proportional to the signal, a constant read-noise floor; Foi et al. 2008, "Practical
Poissonian–Gaussian noise modeling and fitting for single-image raw-data", IEEE TIP 17:1737 —
whose method this follows in a simplified form). From one frame per camera:

1. the high-pass residual ``r = I − G_σ * I`` (Gaussian, σ = 1.5 px) removes the image's smooth
   content; for white noise ``var r = σ²(x)·κ`` with ``κ = Σ (δ − g)²`` over the kernel, divided out;
2. the residual's local variance and the local mean are taken over 8 × 8 blocks; blocks are binned
   by mean, and per bin the 10th percentile of the variances is kept (texture and edges only add
   variance: the low quantile is the blocks that are smooth but for noise, as Foi et al.'s
   "level sets" of smooth regions), divided by that quantile of a block variance of pure noise
   (``χ²_ν/ν`` with ν = 63: the quantile is below the mean by ≈ 23 %);
3. ``a, b`` by non-negative least squares over the bins.

A texel's noise is then ``σ(v)`` of its contributing camera at its value ``v`` (linear units, the
same as the texture). Decoded H.264 frames carry noise that is partly smoothed and spatially
correlated: the estimate reads the part left at the pixel scale, a lower bound of the noise a large
ROI averages down (docs/perfcap.md).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy.optimize import nnls
from scipy.stats import chi2

__all__ = ["NoiseModel", "estimate_noise"]

_SIGMA = 1.5
_BLOCK = 8


@dataclass(frozen=True)
class NoiseModel:
    """``σ²(x) = a·x + b`` per channel: ``a`` (3,), ``b`` (3,) in linear units (and units²)."""

    a: np.ndarray
    b: np.ndarray

    def sigma(self, values: np.ndarray) -> np.ndarray:
        """σ (…, 3) linear units at linear ``values`` (…, 3)."""
        v = np.maximum(np.asarray(values, np.float64), 0.0)
        return np.sqrt(self.a * v + self.b).astype(np.float32)

    def to_dict(self) -> dict:
        return {"a": np.asarray(self.a).tolist(), "b": np.asarray(self.b).tolist()}


def _kappa() -> float:
    g = cv2.getGaussianKernel(int(2 * np.ceil(3 * _SIGMA) + 1), _SIGMA)
    k = -(g @ g.T)
    c = k.shape[0] // 2
    k[c, c] += 1.0
    return float((k ** 2).sum())


def estimate_noise(image: np.ndarray, *, bins: int = 16, quantile: float = 10.0) -> NoiseModel:
    """The Poisson–Gaussian model of one linear frame (H, W, 3) (module docstring)."""
    img = np.nan_to_num(np.asarray(image, np.float32))
    h, w = (img.shape[0] // _BLOCK) * _BLOCK, (img.shape[1] // _BLOCK) * _BLOCK
    kappa = _kappa()
    nu = _BLOCK ** 2 - 1
    bias = float(chi2.ppf(quantile / 100.0, nu) / nu)   # the quantile of a pure-noise block variance
    a_out, b_out = np.zeros(3), np.zeros(3)
    for c in range(3):
        x = img[:h, :w, c]
        r = x - cv2.GaussianBlur(x, (0, 0), _SIGMA)
        blocks = lambda z: z.reshape(h // _BLOCK, _BLOCK, w // _BLOCK, _BLOCK).swapaxes(1, 2).reshape(-1, _BLOCK ** 2)  # noqa: E731
        mean = blocks(x).mean(axis=1)
        var = blocks(r).var(axis=1) / kappa
        ok = (mean > 0.01) & (mean < 0.95)        # no black background, no clipping
        if ok.sum() < 4 * bins:
            continue
        edges = np.quantile(mean[ok], np.linspace(0, 1, bins + 1))
        xs, vs = [], []
        for lo, hi in zip(edges[:-1], edges[1:]):
            sel = ok & (mean >= lo) & (mean <= hi)
            if sel.sum() >= 8:
                xs.append(float(np.median(mean[sel])))
                vs.append(float(np.percentile(var[sel], quantile)) / bias)
        if len(xs) >= 2:
            (a_out[c], b_out[c]), _ = nnls(np.stack([xs, np.ones(len(xs))], axis=1), np.asarray(vs))
    return NoiseModel(a_out, b_out)
