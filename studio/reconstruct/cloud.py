"""Dual-colour point clouds: every point with the clear and the filtered camera's colour.

Thesis §5.6: "Each of these point clouds contains two separate colors one from the left camera
(without filter) and one from the right camera (with filter)" — the six primaries of a surface
point, in each camera's linear RGB (the values the chromophore stage inverts).
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

__all__ = ["DualColourCloud"]


@dataclass
class DualColourCloud:
    """A point cloud in the rig frame.

    ``points`` (N, 3) float32 mm; ``normals`` (N, 3) float32 unit, toward the cameras that saw
    them; ``clear`` and ``filtered`` (N, 3) float32 linear RGB of the clear (left) and the
    filtered (right) camera; ``confidence`` (N,) float32 in [0, 1]; ``pair`` (N,) int16 the stereo
    pair that made the point; ``pixel`` (N, 2) float32 where the clear camera saw it (its own
    image's pixels, distortion included) — which cameras saw a point.
    """

    points: np.ndarray
    normals: np.ndarray
    clear: np.ndarray
    filtered: np.ndarray
    confidence: np.ndarray
    pair: np.ndarray
    pixel: np.ndarray

    def __post_init__(self) -> None:
        n = len(self.points)
        for f in fields(self):
            a = getattr(self, f.name)
            if len(a) != n:
                raise ValueError(f"cloud field {f.name} has {len(a)} rows, points have {n}")

    def __len__(self) -> int:
        return int(len(self.points))

    def subset(self, keep: np.ndarray) -> "DualColourCloud":
        """The points where ``keep`` (bool (N,) or indices)."""
        return DualColourCloud(**{f.name: getattr(self, f.name)[keep] for f in fields(self)})

    @classmethod
    def empty(cls) -> "DualColourCloud":
        z3 = np.zeros((0, 3), np.float32)
        return cls(z3, z3.copy(), z3.copy(), z3.copy(), np.zeros(0, np.float32), np.zeros(0, np.int16),
                   np.zeros((0, 2), np.float32))

    @classmethod
    def concatenate(cls, clouds: list["DualColourCloud"]) -> "DualColourCloud":
        clouds = [c for c in clouds if len(c)]
        if not clouds:
            return cls.empty()
        return cls(**{f.name: np.concatenate([getattr(c, f.name) for c in clouds]) for f in fields(cls)})
