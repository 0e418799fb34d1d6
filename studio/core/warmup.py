"""Compile (first run) or load (later runs) every numerical kernel of the studio.

numba compiles a kernel the first time it is called with a given array type (≈20 s each) and
caches the machine code next to the source; later processes load it in well under a second.
``scripts/bootstrap`` runs ``python -m studio.app.warmup`` (these steps plus the higher layers')
after installing, and the GUI runs it as a background job at start, so no user's first inversion waits for a compiler.
"""

from __future__ import annotations

import sys
import time
from typing import Callable

import numpy as np


def core_steps() -> list[tuple[str, Callable[[], object]]]:
    """The science core's kernels as (name, call) steps, each calling one kernel once on tiny
    inputs for every array type the studio uses. Higher layers add their own
    (:mod:`studio.app.warmup` runs them all)."""
    from studio.core.chromophores import invert
    from studio.core.primaries import SixPrimaryModel
    from studio.core.skin import default_model, fit_reflectance

    steps = []
    skin = default_model()
    steps.append(("skin model", lambda: skin.reflectance_and_jacobian(melanin=0.04, hemoglobin=0.006)))
    steps.append(("skin fit", lambda: fit_reflectance(skin.reflectance(0.04, 0.006)[None], iterations=2)))
    model = SixPrimaryModel.from_library(lut_size=(8, 8))
    steps.append(("lookup surfaces", lambda: model.lut))
    for dtype in (np.float32, np.float64):
        px = model.render(np.array([0.04, 0.05]), np.array([0.006, 0.008])).astype(dtype)
        steps.append((f"six/three inversion ({np.dtype(dtype).name})",
                      lambda px=px: (invert(px, model, "six"), invert(px, model, "three"))))
        steps.append((f"temporal inversion ({np.dtype(dtype).name})",
                      lambda px=px: invert(px, model, "temporal", reference=invert(px, model, "six"))))
    return steps


def run_steps(steps: list[tuple[str, Callable[[], object]]],
              progress: Callable[[float, str], None] | None = None) -> float:
    """Run warm-up steps in order, reporting progress (0-1, message); returns seconds."""
    t0 = time.perf_counter()
    for i, (name, fn) in enumerate(steps):
        if progress is not None:
            progress(i / len(steps), f"preparing {name}")
        fn()
    if progress is not None:
        progress(1.0, "numerical kernels ready")
    return time.perf_counter() - t0


def warm_up(progress: Callable[[float, str], None] | None = None) -> float:
    """The core's kernels only (the whole studio's: :func:`studio.app.warmup.warm_up`); seconds."""
    return run_steps(core_steps(), progress)


def main(warm: Callable[[], float] = warm_up) -> int:
    """Command-line entry: warm up and say how long it took."""
    print("studio: preparing numerical kernels (compiled on the first run only)…", file=sys.stderr, flush=True)
    seconds = warm()
    print(f"studio: kernels ready in {seconds:.1f} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
