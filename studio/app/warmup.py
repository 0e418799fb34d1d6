"""Compile (first run) or load every numerical kernel of the studio: the science core's and the
reconstruction's. It lives in the application layer because it spans layers (the core may not
import the reconstruction); ``scripts/bootstrap`` runs ``python -m studio.app.warmup`` and the GUI
calls :func:`warm_up` as a background job at start."""

from __future__ import annotations

import sys
from typing import Callable

from studio.core.warmup import core_steps, main as _main, run_steps


def warm_up(progress: Callable[[float, str], None] | None = None) -> float:
    """Every kernel of the studio once; progress (0-1, message) as it goes; returns seconds."""
    from studio.reconstruct.warmup import warm_up_reconstruction

    return run_steps(core_steps() + [("stereo and fusion", warm_up_reconstruction)], progress)


if __name__ == "__main__":
    sys.exit(_main(warm_up))
