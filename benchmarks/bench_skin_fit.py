"""Skin-model fit on the 4,392 Xiao et al. 2016 real spectra: accuracy, plausibility and speed,
against a per-spectrum ``scipy.optimize.least_squares`` fit of the same model and priors.

Issue targets: median RMSE ≤ 0.006, p90 ≤ 0.015, < 5 % at a bound, ≥ 1,000 spectra/s.
Run: python benchmarks/bench_skin_fit.py
"""

from __future__ import annotations

import time

import numpy as np
from scipy.optimize import least_squares

from _common import best_of, save, xiao_spectra
from studio.core.skin import PARAM_NAMES, default_model, fit_reflectance


def scipy_fit(spectra: np.ndarray) -> tuple[float, np.ndarray]:
    """The same MAP objective per spectrum with least_squares (2-point Jacobian) on the model."""
    skin = default_model()
    specs = skin.parameters
    free = [n for n in PARAM_NAMES if specs[n].free]
    lo = np.array([specs[n].bounds[0] for n in free])
    hi = np.array([specs[n].bounds[1] for n in free])
    logs = np.array([specs[n].log for n in free])
    u0 = np.array([specs[n].to_u(specs[n].prior_mean) for n in free])
    sd = np.array([specs[n].prior_sd for n in free])

    def phys(u):
        s = 1 / (1 + np.exp(-u))
        lin = lo + (hi - lo) * s
        lg = np.exp(np.log(np.where(logs, lo, 1)) + (np.log(np.where(logs, hi, 1)) - np.log(np.where(logs, lo, 1))) * s)
        return np.where(logs, lg, lin)

    rmse = np.empty(len(spectra))
    t0 = time.perf_counter()
    for i, y in enumerate(spectra):
        def resid(u):
            r = skin.reflectance(**dict(zip(free, phys(u))))
            return np.concatenate([(r - y) / 0.005, (u - u0) / sd])

        res = least_squares(resid, u0)
        rmse[i] = np.sqrt(np.mean((res.fun[:33] * 0.005) ** 2))
    return (time.perf_counter() - t0) / len(spectra), rmse


def main() -> None:
    spectra = xiao_spectra()
    fit_reflectance(spectra[:10])  # load the compiled kernels
    seconds, fit = best_of(lambda: fit_reflectance(spectra))
    s = fit.summary()
    s["spectra_per_second"] = s["n"] / seconds
    plaus = {n: [float(np.percentile(fit.params[n][fit.valid], q)) for q in (5, 50, 95)] for n in fit.free}
    per_spec, rmse_b = scipy_fit(spectra[::88])
    print(f"Xiao 2016: {s['n']} spectra, median RMSE {s['median_rmse']:.4f}, p90 {s['p90_rmse']:.4f}, "
          f"at a bound {s['fraction_at_bound']:.1%}, {s['spectra_per_second']:,.0f} spectra/s")
    print(f"scipy least_squares per spectrum: {per_spec * 1e3:.1f} ms ({1 / per_spec:.0f} spectra/s), "
          f"median RMSE {np.median(rmse_b):.4f} on every 88th spectrum; compiled fit is "
          f"{per_spec * s['spectra_per_second']:.0f}x faster")
    for n, (p5, p50, p95) in plaus.items():
        print(f"  {n:18s} {p5:.4g} | {p50:.4g} | {p95:.4g}   (5 % | median | 95 %)")
    save("skin_fit", {"fit": s, "parameters_p5_median_p95": plaus,
                      "scipy_least_squares": {"seconds_per_spectrum": per_spec, "median_rmse": float(np.median(rmse_b)),
                                              "spectra": len(rmse_b)},
                      "speedup": per_spec * s["spectra_per_second"]})


if __name__ == "__main__":
    main()
