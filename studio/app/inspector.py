"""The hemoglobin inspector's rules, Qt-free: which modes there are, what each needs, how each runs.

One dispatch for the GUI's inspector and ``studio chromophores``:

- ``six``: the six primaries (RGB + filtered RGB) → hemoglobin, melanin, specular, diffuse;
- ``three``: RGB only (what a cross-polarised rig assumes; no specular);
- ``temporal``: melanin held from a reference frame (solved in six mode), hemoglobin and specular
  per texel of the frame;
- ``delta``: ``temporal`` for the frame *and* the reference with the reference's melanin, and
  their difference (Δ hemoglobin; the melanin error is common to both and cancels).

The science is the core's (:func:`studio.core.chromophores.invert`, through the engine steps of
:mod:`studio.engine.chromophore_steps`); this module only decides what is called. Saturation: a
texture pair's clip level (the brightest code its files can hold) becomes the inversion's
``saturation`` a hair below it, so clipped texels are masked, never fitted.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from studio.core.chromophores import DEFAULT_NOISE
from studio.engine import chromophore_steps as steps
from studio.engine.progress import Progress

__all__ = ["Mode", "MODES", "mode", "saturation_limit", "invert_mode"]


@dataclass(frozen=True)
class Mode:
    key: str
    label: str
    needs_reference: bool
    gives_delta: bool


MODES: dict[str, Mode] = {m.key: m for m in (
    Mode("six", "Six primaries (RGB + filtered)", False, False),
    Mode("three", "Three (RGB only, no specular)", False, False),
    Mode("temporal", "Temporal (melanin from reference)", True, False),
    Mode("delta", "Δ hemoglobin vs reference", True, True),
)}


def mode(key: str) -> Mode:
    """The mode called ``key``; ``ValueError`` naming the known ones otherwise."""
    try:
        return MODES[key]
    except KeyError:
        raise ValueError(f"unknown mode {key!r}; modes: {', '.join(MODES)}") from None


def saturation_limit(clip: float | None) -> float | None:
    """A texture pair's clip level → the inversion's saturation threshold (None: nothing clips)."""
    if clip is None or not np.isfinite(clip):
        return None
    return float(clip) * 0.999


def invert_mode(ctx: Progress, frame: np.ndarray, model, key: str, reference: np.ndarray | None = None,
                noise: float = DEFAULT_NOISE, saturation: float | None = None) -> steps.ChromophoreResult:
    """Engine step: invert ``frame`` (H, W, 6) in mode ``key`` (see the module docstring).

    ``reference`` (H, W, 6) is the reference frame's texture pair (temporal and delta modes).
    Raises ``ValueError`` when a mode's input is missing or mismatched."""
    m = mode(key)
    if m.needs_reference and reference is None:
        raise ValueError(f"{key} mode needs a reference frame (its texture pair)")
    if key in ("six", "three"):
        result = steps.run_inversion(ctx, frame, model, key, None, noise, saturation)
    elif key == "temporal":
        if reference.shape != frame.shape:
            raise ValueError(f"frame {frame.shape[:2]} and reference {reference.shape[:2]} differ: "
                             "temporal mode needs textures of one UV layout")
        ref6 = steps.run_inversion(ctx.subrange(0.0, 0.55), reference, model, "six", None, noise, saturation)
        now = steps.run_inversion(ctx.subrange(0.55, 1.0), frame, model, "temporal", ref6.maps, noise, saturation)
        result = steps.ChromophoreResult(now.maps, ref6.maps, mode="temporal")
    else:
        result = steps.run_delta(ctx, frame, reference, model, noise, saturation)
    result.mode = key
    result.summary["mode"] = key
    return result
