"""The camcorder's pipeline after the light: sensor noise, ADC, tone curve, 8-bit codes.

Given a frame's linear value (the white-balanced pixel convention times the camera's gains,
see :mod:`studio.synth.cameras`), a camera records

1. Poisson–Gaussian noise (the standard raw-sensor model, e.g. Foi et al. 2008, "Practical
   Poissonian-Gaussian noise modeling and fitting for single-image raw-data", IEEE TIP 17:1737):
   variance ``g_c·shot·x + (g_c·read)²`` with ``g_c`` the channel's white-balance gain (gain
   amplifies the sensor's noise);
2. a 12-bit ADC (linear values quantised to 4096 levels, clipped at full scale 1.0);
3. the camera's tone curve and rounding to 8-bit code values.

H.264 compression follows in :class:`studio.session.video.VideoWriter`.
"""

from __future__ import annotations

import numba
import numpy as np

from studio.synth.cameras import VirtualCamera

__all__ = ["Sensor", "ADC_LEVELS"]

ADC_LEVELS = 4096


class Sensor:
    """A camera's noise, ADC and tone curve, with its own random stream."""

    def __init__(self, camera: VirtualCamera, rng: np.random.Generator):
        self.camera = camera
        self.rng = rng
        lin = np.arange(ADC_LEVELS, dtype=np.float64) / (ADC_LEVELS - 1)
        #: 8-bit code of every ADC level (the tone curve, rounded)
        self.code_lut = np.clip(np.floor(camera.tone.encode(lin) * 255.0 + 0.5), 0, 255).astype(np.uint8)
        g = np.asarray(camera.wb_gain, dtype=np.float32)
        self._shot = (g * np.float32(camera.noise_shot)).astype(np.float32)
        self._read = (g * np.float32(camera.noise_read)).astype(np.float32)

    def noisy(self, linear: np.ndarray) -> np.ndarray:
        """Linear values with sensor noise (float32, same shape)."""
        x = np.maximum(linear, 0.0).astype(np.float32)
        sd = np.sqrt(x * self._shot + self._read ** 2)
        return x + sd * self.rng.standard_normal(x.shape, dtype=np.float32)

    def record(self, linear: np.ndarray, noise: bool = True) -> np.ndarray:
        """(H, W, 3) uint8 code values of a frame's linear values."""
        x = np.ascontiguousarray(linear, dtype=np.float32)
        if x.ndim != 3 or x.shape[2] != 3:
            raise ValueError(f"a frame is (H, W, 3) linear values, got {x.shape}")
        z = self.rng.standard_normal(x.shape, dtype=np.float32) if noise else np.zeros(x.shape, np.float32)
        out = np.empty(x.shape, np.uint8)
        _record(x.reshape(-1, 3), z.reshape(-1, 3), self._shot, self._read ** 2, self.code_lut,
                out.reshape(-1, 3))
        return out


@numba.njit(cache=True, nogil=True)  # serial: cameras run in parallel threads
def _record(x, z, shot, read2, lut, out):
    top = lut.shape[0] - 1
    for i in range(x.shape[0]):
        for c in range(3):
            v = max(x[i, c], 0.0)
            v = v + np.sqrt(v * shot[c] + read2[c]) * z[i, c]
            level = int(v * top + 0.5)
            out[i, c] = lut[min(max(level, 0), top)]
