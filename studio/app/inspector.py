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

__all__ = ["Mode", "MODES", "mode", "saturation_limit", "invert_mode", "roi_estimate", "roi_time_curve",
           "roi_estimate_step", "format_roi_estimate"]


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


# -- consistent ROI figures ---------------------------------------------------------------------
def _roi_texels(pixels: np.ndarray, rows: slice, cols: slice) -> np.ndarray:
    if pixels.ndim != 3 or pixels.shape[-1] != 6:
        raise ValueError(f"ROI estimates need a texture pair (H, W, 6), got shape {pixels.shape}")
    return pixels[rows, cols]


def roi_estimate(frame: np.ndarray, model, key: str, rows: slice, cols: slice,
                 reference: np.ndarray | None = None, noise: float = DEFAULT_NOISE,
                 saturation: float | None = None) -> dict:
    """The inspector's ROI figures by the joint estimator (:func:`studio.core.roi_estimate.solve_roi`):
    one melanin and hemoglobin for the ROI, per-texel shading and specular — what an ROI mean of
    per-texel solutions only approximates (it keeps their noise-induced bias; issue 12).

    Per mode ``key``: ``six``/``three`` solve the frame's ROI; ``temporal`` and ``delta`` take the
    melanin from the reference frame's ROI (six primaries) and hold it for both frames, and also
    report the reference's hemoglobin, Δ hemoglobin and the relative change. Values are
    (value, 1σ) in volume fractions (the change as a fraction, its σ with the model-mismatch floor).
    ``ValueError`` when the ROI has no usable texel or a mode's reference is missing.
    """
    from studio.core.roi_estimate import roi_pixels, solve_roi

    m = mode(key)
    now = roi_pixels(_roi_texels(frame, rows, cols), saturation)
    out: dict = {"mode": key, "texels": now.texels, "excluded": now.excluded}
    if not m.needs_reference:
        est = solve_roi(now, model, mode="three" if key == "three" else "six", noise=noise)
        out.update(hemoglobin=(float(est.hemoglobin[0]), float(est.hemoglobin_sigma[0])),
                   melanin=(est.melanin, est.melanin_sigma), specular=float(est.specular[0]),
                   birge=est.birge)
        return out
    if reference is None:
        raise ValueError(f"{key} mode needs a reference frame (its texture pair)")
    ref = roi_pixels(_roi_texels(reference, rows, cols), saturation)
    neutral = solve_roi(ref, model, noise=noise)
    est = solve_roi([ref, now], model, melanin=neutral.melanin, melanin_sigma=neutral.melanin_sigma,
                    noise=noise)
    k, k_sigma = est.change(1, 0)
    var_delta = est.covariance[0, 0] + est.covariance[1, 1] - 2 * est.covariance[0, 1]
    out.update(hemoglobin=(float(est.hemoglobin[1]), float(est.hemoglobin_sigma[1])),
               reference_hemoglobin=(float(est.hemoglobin[0]), float(est.hemoglobin_sigma[0])),
               melanin=(est.melanin, est.melanin_sigma), specular=float(est.specular[1]),
               delta_hemoglobin=(float(est.hemoglobin[1] - est.hemoglobin[0]), float(np.sqrt(max(var_delta, 0.0)))),
               relative_change=(k, k_sigma), mismatch_floor=est.mismatch_floor, birge=est.birge,
               reference_texels=ref.texels)
    return out


def roi_time_curve(frames, model, rows: slice, cols: slice, neutral=(0,), noise: float = DEFAULT_NOISE,
                   saturation: float | None = None) -> dict:
    """An ROI's hemoglobin over time: melanin from *all* the neutral frames (one melanin shared
    by their texels, one hemoglobin per frame, solved jointly), then every frame's hemoglobin with
    that melanin held, and its relative change against the neutral frames' mean.

    frames : sequence of texture pairs (H, W, 6) of one UV layout (e.g. a take's frames).
    neutral : indices of the neutral-take frames in ``frames``.
    Returns arrays (F,): hemoglobin, hemoglobin_sigma, relative_change, relative_change_sigma
    (with the model-mismatch floor), texels; and melanin, melanin_sigma.
    """
    from studio.core.roi_estimate import roi_pixels, solve_roi

    data = [roi_pixels(_roi_texels(np.asarray(f), rows, cols), saturation) for f in frames]
    neutral = list(neutral)
    if not neutral or min(neutral) < 0 or max(neutral) >= len(data):
        raise ValueError(f"neutral frames {neutral} are not among the {len(data)} frames")
    base = solve_roi([data[i] for i in neutral], model, noise=noise)
    est = solve_roi(data, model, melanin=base.melanin, melanin_sigma=base.melanin_sigma, noise=noise)
    # relative change against the neutral frames' mean hemoglobin, by the delta method
    h, cov = est.hemoglobin, est.covariance
    g_ref = np.zeros(h.size)
    g_ref[neutral] = 1.0 / len(neutral)
    ref = float(g_ref @ h)
    change = h / ref - 1.0
    sig = np.empty(h.size)
    for f in range(h.size):
        g = -h[f] / ref ** 2 * g_ref
        g[f] += 1.0 / ref
        sig[f] = np.sqrt(max(float(g @ cov @ g), 0.0) + (est.mismatch_floor * change[f]) ** 2)
    return {"hemoglobin": h, "hemoglobin_sigma": est.hemoglobin_sigma, "relative_change": change,
            "relative_change_sigma": sig, "texels": est.texels, "melanin": est.melanin,
            "melanin_sigma": base.melanin_sigma, "neutral": neutral}


def roi_estimate_step(ctx: Progress, frame, model, key, rows, cols, reference=None,
                      noise: float = DEFAULT_NOISE, saturation: float | None = None) -> dict:
    """Engine step of :func:`roi_estimate` (a 2048² ROI's scatter takes ~0.1 s: not on the GUI thread)."""
    ctx.progress(0.0, "joint ROI estimate")
    out = roi_estimate(frame, model, key, rows, cols, reference, noise, saturation)
    ctx.progress(1.0, "ROI estimated")
    return out


def format_roi_estimate(est: dict) -> str:
    """One line per figure of :func:`roi_estimate`, in percent (what the GUI and CLI print)."""
    def pm(name, scale=100.0, signed=False):
        v, s = est[name]
        return f"{v * scale:{'+' if signed else ''}.3f} ± {s * scale:.3f}"

    lines = [f"joint ROI estimate ({est['mode']}, {est['texels']:,} texels"
             + (f", {sum(est['excluded'].values()):,} masked" if est.get("excluded") else "") + ")",
             f"hemoglobin {pm('hemoglobin')} %", f"melanin {pm('melanin')} %"]
    if "relative_change" in est:
        lines += [f"reference hemoglobin {pm('reference_hemoglobin')} %",
                  f"Δ hemoglobin {pm('delta_hemoglobin', signed=True)} %",
                  f"relative change {pm('relative_change', 100.0, True)} % "
                  f"(σ with the {est['mismatch_floor']:.0%} model-mismatch floor)"]
    if est.get("birge", 1.0) > 1.5:
        lines.append(f"residual {est['birge']:.1f}× the stated noise: σ scaled up by it")
    return "\n".join(lines)
