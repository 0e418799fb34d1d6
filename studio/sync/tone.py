"""The tone curve a camera's code values are linearised through, for synchronisation and for
assembling frames: the camera's radiometric calibration when the session has one, else the
camera's nominal curve from the manifest (with a warning: a nominal curve is off by a few % on
a real camcorder, which biases brightness edges by tens of µs and assembled images by a few %).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from studio.session import Session

__all__ = ["CameraTone", "camera_tone"]


@dataclass(frozen=True)
class CameraTone:
    """``lut`` (256, 3) float32: the linear value of every 8-bit code, per channel (R, G, B).
    ``source``: where the curve comes from; ``warning``: set when it is not a calibration."""

    camera: str
    lut: np.ndarray
    source: str
    warning: str | None = None

    def linear(self, rgb: np.ndarray) -> np.ndarray:
        """(…, 3) float32 linear values of (…, 3) uint8 codes."""
        rgb = np.asarray(rgb)
        out = np.empty(rgb.shape, np.float32)
        for c in range(3):
            out[..., c] = self.lut[rgb[..., c], c]
        return out


def camera_tone(session: Session, camera: str) -> CameraTone:
    """The best tone curve the session has for ``camera`` (see the module docstring)."""
    from studio.calibration.store import CalibrationStoreError, load_calibration

    codes = np.arange(256, dtype=np.float64) / 255.0
    try:
        cal = load_calibration(session, camera)
        lut = cal.tone_curve().decode(np.repeat(codes[:, None], 3, axis=1))
        return CameraTone(camera, np.asarray(lut, np.float32), "radiometric calibration")
    except FileNotFoundError:
        why = "it has no radiometric calibration"
    except (CalibrationStoreError, ValueError, KeyError) as exc:
        why = f"its radiometric calibration is unusable ({exc})"
    nominal = session.tone_curve(camera)
    lut = np.repeat(nominal.decode_lut8()[:, None], 3, axis=1)
    return CameraTone(camera, lut.astype(np.float32), f"nominal {nominal.name}",
                      f"camera {camera}: {why}; its frames are linearised through the nominal "
                      f"{nominal.name} curve (run: studio calibrate radiometric {session.root} --camera {camera})")
