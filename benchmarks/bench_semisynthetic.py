"""The thesis's claim on real skin: track a blood change under specular with six primaries.

All 4,392 Xiao 2016 spectra; blood changes k = +25, +50, +100 %; specular 0-0.2 per frame and
texel; 0.5 % noise; ROI of 1 (a texel), 3×3 and 5×5 texels; temporal, six and three (RGB) modes.
Also the noise-free floor (model mismatch alone). Issue target: temporal within 15 % (median).
Run: python benchmarks/bench_semisynthetic.py
"""

from __future__ import annotations

from _common import save, xiao_spectra
from studio.core.primaries import SixPrimaryModel
from studio.core.semisynthetic import track_blood_change
from studio.core.skin import fit_reflectance


def main() -> None:
    spectra = xiao_spectra()
    fit = fit_reflectance(spectra)
    model = SixPrimaryModel.from_library()
    rows = []
    print(f"{model.name}; median |k̂ − k| / k over {int(fit.valid.sum())} spectra")
    print(f"{'k':>5} {'ROI':>4} {'noise':>6} | {'temporal':>8} {'six':>6} {'three':>6}")
    for noise in (0.005, 0.0):
        for change in (0.25, 0.5, 1.0):
            for roi in ((1, 9, 25) if noise else (1,)):
                r = track_blood_change(spectra, model, change, roi=roi, noise=noise, fit=fit)
                e = r.median_error
                rows.append({"change": change, "roi": roi, "noise": noise, **e})
                print(f"{change:>5.2f} {roi:>4d} {noise:>6.3f} | {e['temporal']:>8.3f} {e['six']:>6.3f} {e['three']:>6.3f}")
    save("semisynthetic", {"model": model.name, "rows": rows})


if __name__ == "__main__":
    main()
