"""Speed of the virtual subject's skin maps (studio.synth.skin_maps.make_skin_maps), beside a
yardstick run in the same process (a 1024² Gaussian blur with scipy.ndimage), so a figure from a
loaded machine can be read against the machine's own speed at that moment.

It replaces the test that asserted "1024² in < 2.5 s" (no wall-clock limits in tests).
Run: python benchmarks/bench_skin_maps.py
"""

from __future__ import annotations

import os

import numpy as np

from _common import best_of, save
from studio.synth.skin_maps import make_skin_maps


def main() -> None:
    from scipy.ndimage import gaussian_filter

    make_skin_maps(256, seed=0)   # compile and import once, outside the timings
    noise = np.random.default_rng(0).standard_normal((1024, 1024))
    yard, _ = best_of(lambda: gaussian_filter(noise, 8.0))
    rows = {}
    for size in (256, 512, 1024):
        s, _ = best_of(lambda size=size: make_skin_maps(size, seed=0))
        rows[size] = {"seconds": round(s, 3), "megatexels_per_s": round(size * size / s / 1e6, 2),
                      "in_yardsticks": round(s / yard, 1)}
        print(f"{size:5d}²: {s:.3f} s ({rows[size]['megatexels_per_s']} Mtexel/s, {rows[size]['in_yardsticks']} yardsticks)")
    print(f"yardstick (1024² gaussian_filter σ=8): {yard:.3f} s; load average {os.getloadavg()[0]:.1f}")
    save("skin_maps", {"yardstick_s": round(yard, 3), "load_average": os.getloadavg()[0], "sizes": rows})


if __name__ == "__main__":
    main()
