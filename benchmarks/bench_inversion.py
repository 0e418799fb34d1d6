"""Chromophore inversion speed on a 2048×2048 six-channel texture, against a per-texel
``scipy.optimize.least_squares`` baseline measured in the same run.

The texture is the virtual face (studio.synth) at 2048², rendered through the default camera pair
with 0.5 % noise; the temporal frame carries a blood change (flushed cheeks) and moved specular.
Issue targets on 2 cores: temporal ≥ 20 Mtexel/s, six ≥ 5 Mtexel/s.

**Population textures** (issue 12 item 5): 1024² textures whose texels span the population —
melanin U(0.01, 0.3), hemoglobin U(0.005, 0.1), specular U(0, 0.2), shading U(0.7, 1.0), drawn
independently per texel (no spatial coherence, so the previous texel is no start), rendered through
the default camera pair's lookup surfaces, without and with 0.5 % multiplicative noise; temporal
mode on a second frame with +50 % blood everywhere and a new specular draw, melanin held from the
six-mode result of the first frame. The per-texel least-squares baseline runs on the same texels
in the same run.

The machine is shared: every speed figure is printed with the 1-minute load average at the time,
and as well as the wall-clock rate, the rate from the process's CPU time ×2 cores ("cpu-2core":
what two cores the benchmark had to itself would give, robust to the other jobs' load but not to
their cache pressure).

Run: python benchmarks/bench_inversion.py [--size 2048] [--population 1024] [--baseline 1500]
"""

from __future__ import annotations

import argparse
import os
import time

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


def timed(fn, repeat: int = 3):
    """(best wall s, best CPU s, load average, last result) of ``repeat`` calls."""
    walls, cpus, out = [], [], None
    for _ in range(repeat):
        w0, c0 = time.perf_counter(), time.process_time()
        out = fn()
        walls.append(time.perf_counter() - w0)
        cpus.append(time.process_time() - c0)
    return min(walls), min(cpus), os.getloadavg()[0], out


def population_texture(model, size: int, noise: float, seed: int = 0):
    """(frame 0, frame 1 with +50 % blood, truth dict) of a population texture (module docstring)."""
    rng = np.random.default_rng(seed)
    n = size * size
    mel = rng.uniform(0.01, 0.3, n)
    hb = rng.uniform(0.005, 0.1, n)
    wd = rng.uniform(0.7, 1.0, n)
    frames = []
    for hb_k in (hb, 1.5 * hb):
        px = model.render_lut(mel, hb_k, wd, rng.uniform(0.0, 0.2, n)).astype(np.float64)
        if noise:
            px *= 1.0 + noise * rng.standard_normal(px.shape)
        frames.append(px.astype(np.float32).reshape(size, size, 6))
    return frames[0], frames[1], {"melanin": mel, "hemoglobin": hb}


def population_benchmark(model, size: int, baseline: int) -> dict:
    out = {"size": size}
    cores = os.cpu_count() or 2
    for noise in (0.0, 0.005):
        f0, f1, truth = population_texture(model, size, noise)
        n = size * size
        rec = {}
        w, c, load, ref = timed(lambda: invert(f0, model, "six"))
        rec["six"] = {"wall_mtexel_per_s": n / w / 1e6, "cpu_2core_mtexel_per_s": n / c * cores / 1e6, "load": load}
        w, c, load, cur = timed(lambda: invert(f1, model, "temporal", reference=ref))
        rec["temporal_plus50"] = {"wall_mtexel_per_s": n / w / 1e6, "cpu_2core_mtexel_per_s": n / c * cores / 1e6,
                                  "load": load}
        w, c, load, _ = timed(lambda: invert(f0, model, "temporal", reference=ref))
        rec["temporal_unchanged"] = {"wall_mtexel_per_s": n / w / 1e6, "cpu_2core_mtexel_per_s": n / c * cores / 1e6,
                                     "load": load}
        hb = truth["hemoglobin"]
        rec["six_median_rel_error"] = float(np.nanmedian(np.abs(ref.hemoglobin.ravel() - hb) / hb))
        rec["temporal_median_rel_error"] = float(np.nanmedian(np.abs(cur.hemoglobin.ravel() - 1.5 * hb) / (1.5 * hb)))
        c0, load = time.process_time(), os.getloadavg()[0]
        per_texel, _ = scipy_baseline(f0.reshape(-1, 6), model, baseline)
        rec["scipy_least_squares"] = {"seconds_per_texel": per_texel, "mtexel_per_s": 1e-6 / per_texel,
                                      "cpu_seconds_per_texel": (time.process_time() - c0) / baseline,
                                      "load": load, "texels_timed": baseline}
        out[f"noise_{noise:g}"] = rec
    return out


def face_benchmark(args) -> dict:
    """The virtual face at args.size² (neutral → six, three, temporal on the flushed frame)."""
    sample = make_sample(args.size, noise=0.005)
    model = sample.model
    prepare(model)
    ref_px = sample.frames["neutral"]
    frame = sample.frames["flushed"]
    n = ref_px.shape[0] * ref_px.shape[1]
    invert(ref_px[:4], model, "six")  # load the compiled kernels
    results = {"texels": n, "load": os.getloadavg()[0]}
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
    return results


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--size", type=int, default=2048, help="side of the virtual-face texture (0: skip)")
    ap.add_argument("--baseline", type=int, default=1500, help="texels for the scipy baseline")
    ap.add_argument("--population", type=int, default=1024, help="side of the population textures (0: skip)")
    args = ap.parse_args()
    results = face_benchmark(args) if args.size else {}
    if args.population:
        from studio.core.primaries import SixPrimaryModel

        pop_model = SixPrimaryModel.from_library()
        prepare(pop_model)
        pop = population_benchmark(pop_model, args.population, max(args.baseline // 5, 100))
        results["population"] = pop
        print(f"population textures {args.population}²: Mtexel/s wall (CPU×2 cores) [load]")
        for key in ("noise_0", "noise_0.005"):
            r = pop[key]
            row = "  ".join(f"{m} {r[m]['wall_mtexel_per_s']:.2f} ({r[m]['cpu_2core_mtexel_per_s']:.2f}) [{r[m]['load']:.1f}]"
                            for m in ("six", "temporal_plus50", "temporal_unchanged"))
            b = r["scipy_least_squares"]
            print(f"  {key:11s} {row}; scipy {b['seconds_per_texel'] * 1e3:.2f} ms/texel [{b['load']:.1f}]; "
                  f"median rel. error six {r['six_median_rel_error']:.3f}, temporal {r['temporal_median_rel_error']:.3f}")
    save("inversion", results)


if __name__ == "__main__":
    main()
