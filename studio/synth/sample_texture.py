"""The built-in sample: a clear + filtered texture pair of the virtual face, rendered from the model.

What the hemoglobin-map inspector opens with no data: two frames ("neutral" and "flushed") of a
face texture in UV space, with the ground truth behind them. Chromophore maps come from
:func:`studio.synth.skin_maps.make_skin_maps`; texels are rendered through a camera pair's lookup
surfaces (bilinear, accurate to ~1e-5 against the exact model) in the pixel convention of
:mod:`studio.core.primaries` (:meth:`~studio.core.primaries.SixPrimaryModel.render_lut`):

    I = w_d · LUT(melanin, hemoglobin) + w_s,   w_d = detail · shading,   w_s = specular · lobe

``shading`` (0.75-1.0) is the residual shading a texture keeps after its geometry is unwrapped;
``lobe`` (0-1) places specular highlights on the forehead, nose and cheekbones where a frontal
light mirrors, moved between the two frames as a head would move. The "flushed" frame raises
blood on the cheeks (+60 %), nose and forehead (+30 %), the pattern of anger in Jimenez et al. 2010
(Fig. 12). Noise: Gaussian, a fraction ``noise`` of each value (0.5 % default), and optional
16-bit quantisation as in the PNG files the studio reads.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from studio.core.primaries import SixPrimaryModel
from studio.synth.skin_maps import SkinMaps, make_skin_maps

__all__ = ["SampleTexture", "make_sample"]


@dataclass
class SampleTexture:
    """Two six-channel frames (H, W, 6) float32 and their ground-truth maps (H, W)."""

    frames: dict[str, np.ndarray]
    truth: dict[str, dict[str, np.ndarray]]
    model: SixPrimaryModel
    skin: SkinMaps
    noise: float
    notes: list[str] = field(default_factory=list)


def _bumps(size: int, centres, sigma: float) -> np.ndarray:
    y, x = np.mgrid[0:size, 0:size] / size
    out = np.zeros((size, size))
    for cx, cy, amp in centres:
        out = np.maximum(out, amp * np.exp(-((x - cx) ** 2 + (y - cy) ** 2) / (2 * sigma ** 2)))
    return out


def make_sample(size: int = 512, seed: int = 1, model: SixPrimaryModel | None = None, *,
                noise: float = 0.005, quantize16: bool = True, flush: float = 0.6) -> SampleTexture:
    """Render the sample's two frames (see module docstring). Deterministic for a seed."""
    model = model or SixPrimaryModel.from_library()
    skin = make_skin_maps(size, seed)
    rng = np.random.default_rng(seed + 1000)
    reg = skin.regions
    y, x = np.mgrid[0:size, 0:size] / size
    shading = (0.75 + 0.25 * np.exp(-((x - 0.5) ** 2 / 0.18 + (y - 0.45) ** 2 / 0.3))).astype(np.float32)
    highlights = {"neutral": [(0.5, 0.22, 1.0), (0.5, 0.5, 1.0), (0.32, 0.48, 0.6), (0.68, 0.48, 0.6)],
                  "flushed": [(0.46, 0.25, 1.0), (0.47, 0.52, 0.9), (0.29, 0.5, 0.7), (0.64, 0.46, 0.4)]}
    blood_gain = 1.0 + flush * reg["cheeks"] + 0.5 * flush * (reg["nose"] + reg["forehead"])
    frames, truth = {}, {}
    for name, lobes in highlights.items():
        hb = skin.hemoglobin * (blood_gain if name == "flushed" else 1.0)
        hb = np.clip(hb, 0.0, model.hemoglobin_max).astype(np.float32)
        ws = (skin.specular * _bumps(size, lobes, 0.07)).astype(np.float32)
        wd = (skin.detail * shading).astype(np.float32)
        px = model.render_lut(skin.melanin, hb, wd, ws)
        if noise > 0:
            px = px * (1.0 + noise * rng.standard_normal(px.shape)).astype(np.float32)
        if quantize16:
            px = np.round(np.clip(px, 0.0, 1.0) * 65535.0).astype(np.float32) / 65535.0
        frames[name] = px
        truth[name] = {"melanin": skin.melanin, "hemoglobin": hb, "diffuse": wd, "specular": ws}
    notes = [f"virtual face, seed {seed}, {size}×{size} texels, {model.name}",
             f"noise {noise:.1%} per channel" + (", 16-bit" if quantize16 else "")]
    return SampleTexture(frames, truth, model, skin, noise, notes)
