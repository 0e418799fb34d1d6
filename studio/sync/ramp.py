"""The brightness ramp of a flash split by a rolling shutter, and its sub-row fit.

A row's exposure window ends (and the next frame's begins) ``τ`` later than the row above's
(:mod:`studio.synth.strobe`). A flash of width ``w`` whose centre falls at the boundary of row
``c`` is therefore cut linearly across ``W = w/τ`` rows: the fraction of the flash in the earlier
frame rises from 0 to 1 over rows ``c − W/2 … c + W/2`` (Bradley et al. 2009, "Synchronization and
rolling shutter compensation for consumer video camera arrays", CVPR workshops, §3: the "split
scanline"). The lens blurs the scene before the shutter samples it, so it does not blur the ramp;
what does smear it across rows is the camera's processing (4:2:0 chroma, H.264's transform and
deblocking), modelled as a Gaussian of ``sigma`` rows. The blurred ramp has a closed form:

    ρ(y) = [Ψ(y − c + W/2) − Ψ(y − c − W/2)] / W,    Ψ(x) = x·Φ(x/σ) + σ·φ(x/σ)

(Φ, φ the standard normal CDF and density; σ → 0 gives the clipped linear ramp).

:func:`fit_ramp` fits the centre ``c`` (sub-row), optionally the width, to a measured fraction
profile by weighted robust least squares (scipy's ``least_squares``, soft-L1 loss, so a row hit by
H.264 ringing or a moving highlight does not pull the centre) and returns its standard error.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares
from scipy.special import ndtr

__all__ = ["ramp", "fit_ramp", "RampFit", "BLUR_ROWS"]

#: processing blur across rows (Gaussian σ, rows): 4:2:0 chroma and H.264 smear an edge over about
#: one row; the centre estimate is insensitive to it (the model is symmetric about c)
BLUR_ROWS = 0.7

_SQRT2PI = np.sqrt(2.0 * np.pi)


def _psi(x: np.ndarray, s: float) -> np.ndarray:
    if s <= 0:
        return np.maximum(x, 0.0)
    z = x / s
    return x * ndtr(z) + s * np.exp(-0.5 * z * z) / _SQRT2PI


def ramp(y, centre: float, width: float, sigma: float = BLUR_ROWS) -> np.ndarray:
    """Blurred linear ramp from 0 (above) to 1 (below) centred on row ``centre`` over ``width``
    rows (module docstring). ``y`` rows (any shape); returns the same shape."""
    y = np.asarray(y, dtype=np.float64)
    w = max(float(width), 1e-6)
    return (_psi(y - centre + w / 2, sigma) - _psi(y - centre - w / 2, sigma)) / w


@dataclass(frozen=True)
class RampFit:
    """``centre`` (row, sub-row), its standard error ``sigma`` (rows), ``width`` (rows), amplitude,
    RMS of the weighted residuals and the rows used."""

    centre: float
    sigma: float
    width: float
    amplitude: float
    rms: float
    rows: int

    @property
    def ok(self) -> bool:
        return bool(np.isfinite(self.centre) and np.isfinite(self.sigma))


def fit_ramp(y: np.ndarray, value: np.ndarray, weight: np.ndarray, centre0: float, width0: float, *,
             rising: bool = True, fit_width: bool = False, fit_amplitude: bool = False,
             sigma: float = BLUR_ROWS) -> RampFit:
    """Fit ``value(y) ≈ A·ρ(y)`` (``rising``) or ``A·(1 − ρ(y))`` (falling) by weighted least squares.

    ``y`` (n,) rows, ``value`` (n,) the measured fraction of the flash, ``weight`` (n,) ≥ 0 (inverse
    variance up to a factor); ``centre0``/``width0`` the starting centre and width (rows). The
    width is held at ``width0`` unless ``fit_width``; the amplitude at 1 unless ``fit_amplitude``.
    The standard error comes from the Jacobian at the solution with the residuals' scale.
    """
    y = np.asarray(y, float)
    v = np.asarray(value, float)
    sw = np.sqrt(np.maximum(np.asarray(weight, float), 0.0))
    keep = np.isfinite(v) & (sw > 0)
    y, v, sw = y[keep], v[keep], sw[keep]
    sw = sw / (sw.max() if sw.size and sw.max() > 0 else 1.0)
    nan = RampFit(np.nan, np.nan, width0, 1.0, np.nan, int(y.size))
    npar = 1 + fit_width + fit_amplitude
    if y.size < npar + 3:
        return nan

    def unpack(p):
        c = p[0]
        w = p[1] if fit_width else width0
        a = p[-1] if fit_amplitude else 1.0
        return c, w, a

    def model(p):
        c, w, a = unpack(p)
        r = ramp(y, c, w, sigma)
        return a * (r if rising else 1.0 - r)

    def resid(p):
        return sw * (model(p) - v)

    p0 = [centre0] + ([width0] if fit_width else []) + ([1.0] if fit_amplitude else [])
    lo = [y.min() - width0] + ([1.0] if fit_width else []) + ([0.2] if fit_amplitude else [])
    hi = [y.max() + width0] + ([4.0 * width0 + 10] if fit_width else []) + ([5.0] if fit_amplitude else [])
    p0 = np.clip(p0, np.array(lo) + 1e-9, np.array(hi) - 1e-9)
    # soft-L1 with a scale of a few % of the flash: a row of H.264 ringing or a moving specular
    # highlight counts less than the dozens of rows that agree
    sol = least_squares(resid, p0, bounds=(lo, hi), loss="soft_l1", f_scale=0.03, x_scale="jac")
    c, w, a = unpack(sol.x)
    r = sol.fun
    dof = max(y.size - npar, 1)
    s2 = float(np.sum(r * r) / dof)
    # the Gauss–Newton covariance of the plain weighted residuals (least_squares' own ``jac`` is
    # scaled by the robust loss, which with raw residuals' scale would overstate the error)
    eps = 1e-6 * np.maximum(np.abs(sol.x), 1.0)
    jac = np.stack([(resid(sol.x + np.eye(npar)[i] * eps[i]) - resid(sol.x - np.eye(npar)[i] * eps[i])) / (2 * eps[i])
                    for i in range(npar)], axis=1)
    try:
        cov = np.linalg.inv(jac.T @ jac) * s2
        se = float(np.sqrt(max(cov[0, 0], 0.0)))
    except np.linalg.LinAlgError:
        se = np.nan
    # a centre outside the rows it was fitted on is an extrapolation: not a measurement
    if not (y.min() - 0.5 * w <= c <= y.max() + 0.5 * w):
        se = np.nan
    return RampFit(float(c), se, float(w), float(a), float(np.sqrt(s2)), int(y.size))
