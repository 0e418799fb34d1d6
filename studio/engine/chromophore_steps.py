"""Engine steps of the chromophore stage: job functions ``fn(ctx, ...)`` for :class:`Engine`.

Each step reports progress through ``ctx`` and stops at the next block of texels when cancelled
(:func:`studio.core.chromophores.invert` checks between blocks of 262,144 texels, ~15-50 ms).
Building a pair's lookup surfaces and start tables (~1-2 s, once per model) is reported as the
first tenth of a step.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from studio.core.chromophores import DEFAULT_NOISE, ChromophoreMaps, invert, prepare
from studio.core.images import read_texture_pair, write_maps
from studio.core.primaries import SixPrimaryModel

__all__ = ["ChromophoreResult", "prepare_model", "run_inversion", "run_delta", "load_pair",
           "export_maps"]


@dataclass
class ChromophoreResult:
    """Maps of a frame, and for Δ-hemoglobin the reference frame's maps and the difference.

    ``summary`` (statistics and status counts) is computed on the worker thread, so a GUI showing
    the result of a 4-Mtexel texture does not spend half a second on percentiles.
    """

    maps: ChromophoreMaps
    reference: ChromophoreMaps | None = None
    delta_hemoglobin: np.ndarray | None = None
    summary: dict | None = None
    mode: str = ""     # the mode asked for (six, three, temporal, delta); maps.mode is the solver's

    @property
    def relative_change(self) -> np.ndarray | None:
        """Hemoglobin now / reference − 1 per texel. More robust than Δ in volume fraction: the
        lookup surfaces' population skin parameters rescale Ch per subject but barely its ratio
        (semi-synthetic test on real spectra, docs/science.md §5). Computed once (on the worker
        that made the result: a 4-Mtexel division is 20 ms a GUI must not spend per ROI move)."""
        if self.delta_hemoglobin is None or self.reference is None:
            return None
        cached = self.__dict__.get("_relative_change")
        if cached is None:
            with np.errstate(invalid="ignore", divide="ignore"):
                cached = self.__dict__["_relative_change"] = self.maps.hemoglobin / self.reference.hemoglobin - 1.0
        return cached

    def __post_init__(self) -> None:
        self.mode = self.mode or ("delta" if self.delta_hemoglobin is not None else self.maps.mode)
        self.relative_change   # noqa: B018 — computed here, on the worker thread
        if self.summary is None:
            self.summary = self.maps.summary()
            self.summary["mode"] = self.mode
            if self.delta_hemoglobin is not None:
                for name, values in (("delta_hemoglobin", self.delta_hemoglobin),
                                     ("relative_change", self.relative_change)):
                    v = values[np.isfinite(values)]
                    if v.size:
                        self.summary[name] = {"median": float(np.median(v)), "p5": float(np.percentile(v, 5)),
                                              "p95": float(np.percentile(v, 95))}


def prepare_model(ctx, model: SixPrimaryModel) -> SixPrimaryModel:
    """Build the lookup surfaces and start tables now (not on the first texel), with progress."""
    ctx.progress(0.0, "building lookup surfaces and start tables")
    prepare(model)
    ctx.progress(1.0, "model ready")
    return model


def run_inversion(ctx, pixels: np.ndarray, model: SixPrimaryModel, mode: str = "six",
                  reference: ChromophoreMaps | None = None, noise: float = DEFAULT_NOISE,
                  saturation: float | None = None) -> ChromophoreResult:
    """Invert a texture (H, W, 6) in one mode; temporal mode needs ``reference`` maps."""
    prepare_model(ctx.subrange(0.0, 0.1), model)
    maps = invert(pixels, model, mode, reference, noise=noise, saturation=saturation,
                  progress=ctx.subrange(0.1, 1.0).progress)
    return ChromophoreResult(maps)


def run_delta(ctx, frame: np.ndarray, reference_frame: np.ndarray, model: SixPrimaryModel,
              noise: float = DEFAULT_NOISE, saturation: float | None = None) -> ChromophoreResult:
    """Δ-hemoglobin of ``frame`` against ``reference_frame`` (both (H, W, 6), one UV layout).

    Melanin comes from the reference frame in six-primary mode; then *both* frames are solved in
    temporal mode with that melanin, so the melanin error is common to both and cancels in the
    difference (semi-synthetic test: the difference of two six-mode solves is noisier).
    """
    if frame.shape != reference_frame.shape:
        raise ValueError(f"frame {frame.shape[:2]} and reference {reference_frame.shape[:2]} differ: "
                         "Δ-hemoglobin needs textures of one UV layout")
    prepare_model(ctx.subrange(0.0, 0.05), model)
    ref6 = invert(reference_frame, model, "six", noise=noise, saturation=saturation,
                  progress=ctx.subrange(0.05, 0.55).progress)
    ref_t = invert(reference_frame, model, "temporal", ref6, noise=noise, saturation=saturation,
                   progress=ctx.subrange(0.55, 0.75).progress)
    now = invert(frame, model, "temporal", ref6, noise=noise, saturation=saturation,
                 progress=ctx.subrange(0.75, 1.0).progress)
    return ChromophoreResult(now, ref_t, now.hemoglobin - ref_t.hemoglobin)


def load_pair(ctx, clear: str | Path, filtered: str | Path) -> tuple[np.ndarray, float]:
    """Read a clear + filtered texture pair (see :func:`studio.core.images.read_texture_pair`)."""
    ctx.progress(0.0, f"reading {Path(clear).name}")
    pair = read_texture_pair(clear, filtered)
    ctx.progress(1.0, "textures read")
    return pair


def export_maps(ctx, result: ChromophoreResult, folder: str | Path, formats=("exr", "png"),
                provenance: dict | None = None) -> list[Path]:
    """Write every map of a result (and Δ-hemoglobin when present) to ``folder``."""
    m = result.maps
    maps = {name: getattr(m, name) for name in ChromophoreMaps.MAP_NAMES}
    maps["status"] = m.status.astype(np.float32)
    if result.delta_hemoglobin is not None:
        maps["delta_hemoglobin"] = result.delta_hemoglobin
        maps["relative_change"] = result.relative_change
    prov = {"mode": m.mode, "noise": m.noise, "model": m.model_name, "summary": m.summary(),
            **(provenance or {})}
    ctx.progress(0.0, f"writing {len(maps)} maps")
    paths = write_maps(folder, maps, formats, prov)
    ctx.progress(1.0, f"wrote {len(paths)} files")
    return paths
