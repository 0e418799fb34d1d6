"""Choose the skin parameters the six-primary lookup surfaces hold fixed, from real skin.

The lookup surfaces vary melanin and hemoglobin; the other skin parameters are held. Population
medians of per-spectrum fits are one choice; this script finds the values that make the surfaces
represent real skin *in camera space* best: minimise the median six-primary residual of the Xiao
2016 spectra (every other spectrum, the training half) through the default camera pair
(Nelder-Mead from the medians). It then scores both choices on the held-out half with the
semi-synthetic protocol. The result goes to ``[lookup_surfaces]`` in resources/skin/skin_model.toml.

Run: python benchmarks/tune_lookup_skin.py
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import minimize

from _common import save, xiao_spectra
from studio.core.chromophores import invert
from studio.core.primaries import SixPrimaryModel
from studio.core.semisynthetic import track_blood_change
from studio.core.skin import fit_reflectance

NAMES = ("melanin_blend", "oxygenation", "scattering", "mie_power", "dermis_scattering")
LO = np.array([0.0, 0.0, 0.1, 0.0, 0.1])
HI = np.array([1.0, 1.0, 3.0, 4.0, 2.0])


def main() -> None:
    spectra = xiao_spectra()
    train, test = spectra[0::2], spectra[1::2]
    f_train, f_test = fit_reflectance(train), fit_reflectance(test)
    base = SixPrimaryModel.from_library()
    clear, filt, light = base.clear_response, base.filtered_response, base.illuminant
    medians = np.array([np.median(f_train.params[n][f_train.valid]) for n in NAMES])
    body = (train - f_train.params["surface"][:, None])[f_train.valid][::2]

    def residual(p):
        p = np.clip(p, LO, HI)
        m = SixPrimaryModel(clear, filt, light, skin_params=dict(zip(NAMES, p)), lut_size=(96, 96))
        return float(np.nanmedian(invert(m.project(body), m, "six", noise=1e-4).residual))

    res = minimize(residual, medians, method="Nelder-Mead", options={"maxfev": 120, "xatol": 1e-3})
    tuned = np.clip(res.x, LO, HI)
    rows = {}
    for label, p in (("medians", medians), ("tuned", tuned)):
        m = SixPrimaryModel(clear, filt, light, skin_params=dict(zip(NAMES, p)))
        rows[label] = {"params": dict(zip(NAMES, map(float, p))), "train_residual": residual(p),
                       "held_out_roi25": track_blood_change(test, m, 0.5, roi=25, fit=f_test).median_error,
                       "held_out_noise_free": track_blood_change(test, m, 0.5, roi=1, noise=0.0, fit=f_test).median_error}
        print(f"{label}: {rows[label]['params']}\n  camera-space residual {rows[label]['train_residual']:.2e}; "
              f"held-out +50 % blood, 5×5 ROI: {rows[label]['held_out_roi25']}; "
              f"noise-free texel: {rows[label]['held_out_noise_free']}")
    save("tune_lookup_skin", rows)


if __name__ == "__main__":
    main()
