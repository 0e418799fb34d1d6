"""The split-flash ramp model and its sub-row fit."""

from __future__ import annotations

import numpy as np
import pytest

from studio.sync.ramp import fit_ramp, ramp


def test_closed_form_is_the_linear_ramp_blurred():
    y = np.linspace(-30, 30, 601)
    for sigma in (0.0, 0.7, 2.0):
        got = ramp(y, 1.3, 17.0, sigma)
        lin = np.clip((y - 1.3) / 17.0 + 0.5, 0, 1)
        if sigma == 0:
            np.testing.assert_allclose(got, lin, atol=1e-12)
            continue
        # numerical convolution of the clipped ramp with the Gaussian
        u = np.linspace(-6 * sigma, 6 * sigma, 1201)
        g = np.exp(-0.5 * (u / sigma) ** 2)
        g /= g.sum()
        num = np.array([np.sum(g * np.clip((yy - u - 1.3) / 17.0 + 0.5, 0, 1)) for yy in y])
        np.testing.assert_allclose(got, num, atol=2e-4)
    # symmetric about its centre: ρ(c + x) + ρ(c − x) = 1
    x = np.linspace(0, 20, 50)
    np.testing.assert_allclose(ramp(5 + x, 5, 17, 0.7) + ramp(5 - x, 5, 17, 0.7), 1.0, atol=1e-12)


@pytest.mark.parametrize("rising", [True, False])
def test_fit_recovers_the_centre_and_its_error_falls_with_more_rows(rising):
    rng = np.random.default_rng(1)
    errs = {}
    for width in (12.0, 48.0):            # a wider ramp (more rows across the flash) …
        e, s = [], []
        for _ in range(60):
            c = rng.uniform(40, 60)
            y = np.arange(0, 100)
            v = ramp(y, c, width) if rising else 1 - ramp(y, c, width)
            v = v + rng.normal(0, 0.01, y.size)
            fit = fit_ramp(y, v, np.ones(y.size), c + rng.uniform(-3, 3), width, rising=rising)
            e.append(fit.centre - c)
            s.append(fit.sigma)
        errs[width] = (np.std(e), np.median(s))
        # the reported standard error is the real scatter's (within 30 %)
        assert np.median(s) == pytest.approx(np.std(e), rel=0.3)
    # … gives a smaller error *in time* (rows × row time ∝ rows × width⁻¹): per row it grows
    # only as √width, so the time error falls as 1/√width
    t12, t48 = errs[12.0][0] / 12.0, errs[48.0][0] / 48.0
    assert t48 < 0.7 * t12


def test_fit_refuses_an_extrapolated_centre():
    y = np.arange(0, 20)
    v = np.zeros(y.size)  # all dark: no ramp in these rows
    fit = fit_ramp(y, v + 1e-4, np.ones(y.size), 10.0, 17.0)
    assert not fit.ok
