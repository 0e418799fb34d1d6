"""Chromophore inversion speed on a 2048×2048 six-channel texture, against a per-texel
``scipy.optimize.least_squares`` baseline measured in the same run.

The texture is the virtual face (studio.synth) at 2048², rendered through the default camera pair
with 0.5 % noise; the temporal frame carries a blood change (flushed cheeks) and moved specular.
Issue targets on 2 cores: temporal ≥ 20 Mtexel/s, six ≥ 5 Mtexel/s.

Run: python benchmarks/bench_inversion.py [--size 2048] [--baseline 1500]
"""

from __future__ import annotations

import argparse

import numpy as np
from scipy.optimize import least_squares

from _common import best_of, save
from studio.core.chromophores import invert, prepare
from studio.synth.sample_texture import make_sample


def scipy_baseline(pixels: np.ndarray, model, n: int) -> tuple[float, np.ndarray]:
    """Per-texel least_squares over (melanin, hemoglobin, w_d, w_s) on the same lookup surfaces
    (bilinear, SciPy's RegularGridInterpolator), the obvious way to write the inversion."""
    from scipy.interpolate import RegularGridInterpolator

    ax = model.axes
    interp = RegularGridInterpolator((ax.u, ax.v), model.lut, bounds_error=False, fill_value=None)
    rng = np.random.default_rng(0)
    idx = rng.choice(pixels.shape[0], n, replace=False)
    out = np.empty(n)

    def run():
        for k, i in enumerate(idx):
            px = pixels[i].astype(float)

            def resid(p):
                return p[2] * interp([[p[0], p[1]]])[0] + p[3] - px

            r = least_squares(resid, [0.45, 0.3, 1.0, 0.05], bounds=([0, 0, 0, -1], [1, 1, 10, 2]))
            out[k] = model.hemoglobin_max * r.x[1] ** 3
        return out

    import time
    t0 = time.perf_counter()
    run()
    return (time.perf_counter() - t0) / n, idx


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--size", type=int, default=2048)
    ap.add_argument("--baseline", type=int, default=1500, help="texels for the scipy baseline")
    args = ap.parse_args()
    sample = make_sample(args.size, noise=0.005)
    model = sample.model
    prepare(model)
    ref_px = sample.frames["neutral"]
    frame = sample.frames["flushed"]
    n = ref_px.shape[0] * ref_px.shape[1]
    invert(ref_px[:4], model, "six")  # load the compiled kernels
    results = {"texels": n}
    t_six, ref = best_of(lambda: invert(ref_px, model, "six"))
    t_three, _ = best_of(lambda: invert(ref_px, model, "three"))
    t_temp, cur = best_of(lambda: invert(frame, model, "temporal", reference=ref))
    # the reference frame itself: every optimum in the reference's lookup cell (one cell solve per
    # texel); on the flushed frame blood changes and per-texel noise (σ(Ch)/Ch ≈ 30 % at 0.5 %
    # noise) move each texel's optimum by several cells
    t_same, _ = best_of(lambda: invert(ref_px, model, "temporal", reference=ref))
    for name, t in (("six", t_six), ("three", t_three), ("temporal", t_temp), ("temporal_unchanged", t_same)):
        results[name] = {"seconds": t, "mtexel_per_s": n / t / 1e6}
    per_texel, idx = scipy_baseline(ref_px.reshape(-1, 6), model, args.baseline)
    results["scipy_least_squares"] = {"seconds_per_texel": per_texel, "mtexel_per_s": 1e-6 / per_texel,
                                      "texels_timed": args.baseline}
    results["speedup_six_vs_scipy"] = per_texel / (t_six / n)
    hb_true = sample.truth["flushed"]["hemoglobin"]
    results["temporal_median_rel_error"] = float(np.nanmedian(np.abs(cur.hemoglobin - hb_true) / hb_true))
    print(f"{n:,} texels on {results.get('machine', '')}")
    for name in ("six", "three", "temporal", "temporal_unchanged"):
        print(f"  {name:9s} {results[name]['seconds']:.3f} s  {results[name]['mtexel_per_s']:6.1f} Mtexel/s")
    print(f"  scipy least_squares per texel: {per_texel * 1e3:.2f} ms  ({1e-3 / per_texel:.2f} ktexel/s); "
          f"six mode is {results['speedup_six_vs_scipy']:,.0f}x faster")
    save("inversion", results)


if __name__ == "__main__":
    main()
