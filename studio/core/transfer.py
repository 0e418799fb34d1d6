"""Tone curves (opto-electronic transfer functions): linear scene value ↔ 8-bit code value.

Camcorders record no RAW: each applies a tone curve before compression (thesis §4.1 assumes the
main non-linearity is a gamma). A :class:`ToneCurve` maps linear values in [0, 1] to code values
in [0, 1] (``encode``) and back (``decode``). Named nominal curves:

* ``"bt709"`` — ITU-R BT.709-6 §1.2 OETF: V = 4.5·L for L < 0.018, 1.099·L^0.45 − 0.099 above;
* ``"srgb"`` — IEC 61966-2-1 encoding (12.92·L below 0.0031308, 1.055·L^(1/2.4) − 0.055 above);
* ``"linear"`` — identity.

A tabulated curve (``ToneCurve.from_table``) holds a calibrated or ground-truth curve: code values
at evenly spaced linear samples, strictly increasing; ``decode`` inverts it by interpolation.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["ToneCurve", "tone_curve", "NOMINAL_CURVES"]

NOMINAL_CURVES = ("bt709", "srgb", "linear")


def _bt709_encode(x):
    x = np.clip(x, 0.0, 1.0)
    return np.where(x < 0.018, 4.5 * x, 1.099 * np.power(x, 0.45) - 0.099)


def _bt709_decode(v):
    v = np.clip(v, 0.0, 1.0)
    return np.where(v < 0.081, v / 4.5, np.power((v + 0.099) / 1.099, 1.0 / 0.45))


def _srgb_encode(x):
    x = np.clip(x, 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1.0 / 2.4) - 0.055)


def _srgb_decode(v):
    v = np.clip(v, 0.0, 1.0)
    return np.where(v <= 0.04045, v / 12.92, np.power((v + 0.055) / 1.055, 2.4))


@dataclass(frozen=True)
class ToneCurve:
    """A monotone transfer between linear [0, 1] and code [0, 1].

    ``table`` (N,) holds code values at linear ``linspace(0, 1, N)`` for tabulated curves; it is
    ``None`` for the named analytic curves.
    """

    name: str
    table: np.ndarray | None = None

    @classmethod
    def from_table(cls, codes, name: str = "table") -> "ToneCurve":
        t = np.asarray(codes, dtype=np.float64)
        if t.ndim != 1 or t.size < 2:
            raise ValueError("a tone-curve table needs ≥ 2 code values")
        if not np.all(np.isfinite(t)) or t[0] < 0 or t[-1] > 1:
            raise ValueError("tone-curve code values must be finite and within [0, 1]")
        if np.any(np.diff(t) <= 0):
            raise ValueError("a tone curve must be strictly increasing")
        return cls(name, t)

    def encode(self, linear) -> np.ndarray:
        """Code values in [0, 1] of linear values (clipped to [0, 1] first)."""
        x = np.asarray(linear)
        if self.table is not None:
            grid = np.linspace(0.0, 1.0, self.table.size)
            return np.interp(np.clip(x, 0, 1), grid, self.table)
        if self.name == "bt709":
            return _bt709_encode(x)
        if self.name == "srgb":
            return _srgb_encode(x)
        return np.clip(x, 0.0, 1.0)

    def decode(self, code) -> np.ndarray:
        """Linear values of code values in [0, 1]."""
        v = np.asarray(code)
        if self.table is not None:
            grid = np.linspace(0.0, 1.0, self.table.size)
            return np.interp(np.clip(v, self.table[0], self.table[-1]), self.table, grid)
        if self.name == "bt709":
            return _bt709_decode(v)
        if self.name == "srgb":
            return _srgb_decode(v)
        return np.clip(v, 0.0, 1.0)

    def decode_lut8(self) -> np.ndarray:
        """(256,) float32: linear value of every 8-bit code (for fast frame linearisation)."""
        return self.decode(np.arange(256) / 255.0).astype(np.float32)

    def to_dict(self) -> dict:
        return {"name": self.name, **({"table": self.table.tolist()} if self.table is not None else {})}

    @classmethod
    def from_dict(cls, d: dict) -> "ToneCurve":
        if "table" in d:
            return cls.from_table(d["table"], d.get("name", "table"))
        return tone_curve(d["name"])


def tone_curve(name: str) -> ToneCurve:
    """A named nominal curve (:data:`NOMINAL_CURVES`)."""
    if name not in NOMINAL_CURVES:
        raise ValueError(f"unknown tone curve {name!r}; known: {', '.join(NOMINAL_CURVES)}")
    return ToneCurve(name)
