"""Colours and display conversions shared by the calibration review widgets and the report.

Badges use traffic-light colours that stay legible on the studio's dark background and on the
report's white page; ΔE is mapped green → amber → red so the chart layout reads like the badges.
"""

from __future__ import annotations

import itertools

import numpy as np
from PySide6.QtGui import QColor

from studio.gui.inspector.map_view import display_rgb

BADGE_COLOURS = {"pass": "#2e9d57", "warn": "#d99a1e", "fail": "#d64541", "none": "#6b6b6b"}
CHANNEL_COLOURS = ("#ff5a5a", "#4fd26b", "#5a8cff")
CHANNELS = ("R", "G", "B")
FLAG_COLOURS = {"ok": None, "outlier": "#d64541", "excluded": "#808080", "saturated": "#b07cff",
                "dark": "#4a4a8a"}
BACKGROUND = "#1e1e1e"
def badge_colour(badge: str) -> QColor:
    return QColor(BADGE_COLOURS.get(badge, BADGE_COLOURS["none"]))


def de_colour(value: float, pass_max: float, fail_at: float) -> QColor:
    """Green at 0, amber at ``pass_max``, red from ``fail_at`` (NaN: grey)."""
    if not np.isfinite(value):
        return QColor(BADGE_COLOURS["none"])
    stops = [(0.0, QColor("#2e9d57")), (pass_max, QColor("#d9c21e")), (fail_at, QColor("#d64541"))]
    if value >= fail_at:
        return QColor(stops[-1][1])
    for (x0, c0), (x1, c1) in itertools.pairwise(stops):
        if value <= x1:
            t = 0.0 if x1 <= x0 else (value - x0) / (x1 - x0)
            return QColor.fromRgbF(*(a + (b - a) * t for a, b in zip(c0.getRgbF()[:3], c1.getRgbF()[:3])))
    return QColor(stops[-1][1])


def de_colours(values: np.ndarray, pass_max: float, fail_at: float) -> np.ndarray:
    """:func:`de_colour` of many values at once: (N,) → (N, 3) uint8 RGB (NaN: grey)."""
    v = np.asarray(values, float)
    stops = np.array([[0x2e, 0x9d, 0x57], [0xd9, 0xc2, 0x1e], [0xd6, 0x45, 0x41]], float)
    xs = [0.0, pass_max, max(fail_at, pass_max + 1e-12)]
    rgb = np.stack([np.interp(np.nan_to_num(v, nan=0.0), xs, stops[:, c]) for c in range(3)], axis=-1)
    rgb[~np.isfinite(v)] = [0x6b, 0x6b, 0x6b]   # BADGE_COLOURS["none"]
    return np.round(rgb).astype(np.uint8)


def swatch_colours(linear: np.ndarray, white: float) -> np.ndarray:
    """(J, 3) linear white-balanced camera values → (J, 3) uint8 display RGB.

    Scaled so that ``white`` (the brightest neutral patch's level) shows near display white; the
    camera's RGB is shown as if it were linear sRGB, which is what a white-balanced camcorder
    approximates — good enough to compare captured with reconstructed side by side.
    """
    scaled = np.asarray(linear, float) * (0.95 / max(float(white), 1e-6))
    return np.round(display_rgb(scaled) * 255).astype(np.uint8)


def white_level(observed: np.ndarray, neutral: np.ndarray) -> float:
    """Level of the brightest neutral patch (the display scale of :func:`swatch_colours`)."""
    obs = np.asarray(observed, float)
    pool = obs[np.asarray(neutral, bool)] if np.any(neutral) else obs
    return float(np.nanmax(pool.mean(axis=1))) if pool.size else 1.0
