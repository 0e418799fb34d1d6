"""The multispectral capture of the charts (thesis §4.2.1).

A monochrome camera behind a liquid-crystal tunable filter images the chart in 33 bands
(400–720 nm, 10 nm), each at three exposures (bracketing, merged to HDR later: Robertson et al.
1999), under the rig's LED light (steady). Its system sensitivity s(λ) — sensor quantum
efficiency × LCTF peak transmission, low in the blue as real LCTFs are — is a factory
calibration the studio receives with the device (thesis: "calibrated using a reference light
source and a factory calibrated spectroradiometer"); it is written next to the images.

Per band b and exposure e the 12-bit value of a pixel is

    DN = clip(exposure_e · s(λ_b) · L(λ_b) · R(λ_b) · w_d · K + noise, 0, 4095)

(dark frame already subtracted, as the camera does), stored as 16-bit PNG (DN · 16).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from studio.core.spectra import WAVELENGTHS
from studio.session.atomic import atomic_path, write_json_atomic
from studio.synth.cameras import FACE_CENTRE, LedPanel, VirtualCamera, look_at
from studio.core.charts import BLACK_CARD_REFLECTANCE, Chart
from studio.synth.planar import PlanarTarget, rotation_xyz
from studio.synth.render import finish_flash

__all__ = ["MultispectralCamera", "capture_chart", "chart_pose", "write_calibration", "EXPOSURE_RATIOS"]

EXPOSURE_RATIOS = (0.25, 1.0, 4.0)
FULL_SCALE = 4095


@dataclass
class MultispectralCamera:
    width: int
    height: int
    sensitivity: np.ndarray           # (33,) system sensitivity, peak 1
    counts_per_unit: float = 2600.0   # DN for unit sensitivity × radiance × exposure 1 ms
    read_noise_dn: float = 2.5
    electrons_per_dn: float = 4.0

    @classmethod
    def default(cls, width: int, height: int) -> "MultispectralCamera":
        wl = WAVELENGTHS
        qe = np.exp(-0.5 * ((wl - 560.0) / 110.0) ** 2)           # a monochrome CMOS sensor
        lctf = 0.08 + 0.42 * np.clip((wl - 400.0) / 320.0, 0, 1) ** 0.8  # LCTFs pass little blue
        s = qe * lctf
        return cls(width, height, s / s.max())

    def camera(self) -> VirtualCamera:
        """Its geometry as a pinhole camera 900 mm in front of the chart (no distortion)."""
        from studio.core.transfer import tone_curve

        centre = FACE_CENTRE + np.array([0.0, 0.0, 900.0])
        R = look_at(centre, FACE_CENTRE)
        f = self.height / 2.0 / (240.0 / 2.0 / 900.0)
        K = np.array([[f, 0, self.width / 2 - 0.5], [0, f, self.height / 2 - 0.5], [0, 0, 1.0]])
        one = np.ones(3)
        return VirtualCamera("multispectral", 0, 0, "left", None, self.width, self.height, K, np.zeros(5),
                             R, -R @ centre, np.ones((33, 3)), one, tone_curve("linear"), one, 0.0, 0.0,
                             1.0, 0.0, 0.0, model="virtual LCTF multispectral camera")

    def to_dict(self) -> dict:
        return {"wavelengths_nm": WAVELENGTHS.tolist(), "sensitivity": self.sensitivity.tolist(),
                "counts_per_unit": self.counts_per_unit, "read_noise_dn": self.read_noise_dn,
                "electrons_per_dn": self.electrons_per_dn, "bit_depth": 12,
                "note": "system sensitivity (sensor QE × LCTF peak transmission), peak 1; DN = "
                        "exposure_ms · counts_per_unit · sensitivity · radiance (dark-subtracted)"}


def chart_pose() -> tuple[np.ndarray, np.ndarray]:
    """Where the chart stands for the multispectral capture: (R, t), chart → world (mm)."""
    return rotation_xyz(0.0, 0.0, 0.5), FACE_CENTRE.copy()


def capture_chart(ms: MultispectralCamera, chart: Chart, lights: list[LedPanel], illuminant: np.ndarray,
                  folder: Path, rel_folder: str, seed: int, progress=None) -> list[dict]:
    """Write the 33 × 3 images of ``chart``; returns manifest entries (band_nm, exposure_ms, path)."""
    cam = ms.camera()
    target = PlanarTarget(chart.width_mm, chart.height_mm, grid=24)
    pose = chart_pose()
    labels = chart.label_image(2.0)
    # one render of the shading with a unit texture; the bands differ only in reflectance and light
    ones = np.ones(labels.shape + (3,), np.float32)
    shading = finish_flash(target.render(cam.scaled(2), pose, ones, lights), 2, 0.5).linear[..., 0]
    rng = np.random.default_rng([int(seed), 71])
    entries = []
    for b, wl in enumerate(WAVELENGTHS):
        refl_tex = np.full(labels.shape, BLACK_CARD_REFLECTANCE, np.float32)
        inside = labels >= 0
        refl_tex[inside] = chart.spectra[labels[inside], b]
        refl = finish_flash(target.render(cam.scaled(2), pose, np.repeat(refl_tex[..., None], 3, 2), lights,
                                          background=np.zeros((cam.height * 2, cam.width * 2, 3), np.float32)),
                            2, 0.5).linear[..., 0]
        band_peak = chart.spectra[:, b].max() * illuminant[b] * ms.sensitivity[b]
        # auto-exposure: the middle exposure puts the band's brightest patch at 60 % of full scale
        base_ms = 0.6 * FULL_SCALE / max(ms.counts_per_unit * band_peak * float(shading.max()), 1e-9)
        base_ms = float(np.clip(base_ms, 0.05, 2000.0))
        radiance = refl * illuminant[b] * ms.sensitivity[b]
        for e, ratio in enumerate(EXPOSURE_RATIOS):
            expo = round(base_ms * ratio, 4)
            dn = radiance * ms.counts_per_unit * expo
            electrons = rng.poisson(np.maximum(dn, 0) * ms.electrons_per_dn) / ms.electrons_per_dn
            dn = electrons + rng.normal(0, ms.read_noise_dn, dn.shape)
            dn = np.clip(np.round(dn), 0, FULL_SCALE).astype(np.uint16)
            rel = f"{rel_folder}/band-{int(wl):03d}nm-exp{e}.png"
            with atomic_path(folder / f"band-{int(wl):03d}nm-exp{e}.png") as tmp:
                if not cv2.imwrite(str(tmp), (dn * 16).astype(np.uint16)):
                    raise OSError(f"could not write {tmp}")
            entries.append({"band_nm": float(wl), "exposure_ms": expo, "path": rel})
        if progress is not None:
            progress((b + 1) / len(WAVELENGTHS), f"multispectral {chart.name}: {int(wl)} nm")
    return entries


def write_calibration(ms: MultispectralCamera, path: Path) -> None:
    """The multispectral system's factory calibration (JSON)."""
    write_json_atomic(path, {"format": "studio.multispectral-calibration/1", **ms.to_dict()})
