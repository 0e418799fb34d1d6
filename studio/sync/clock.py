"""A camera's clock on one recording, as the fit gives it: when each row of each frame exposes.

Row ``y`` of file frame ``k`` integrates light over ``[b(k, y), b(k + 1, y)]`` with the
exposure boundary

    b(k, y) = start + (k + d(k))·T + y·τ,     τ = readout / (rows − 1)

(T the frame period, exposure = frame period: "shutter open all frame long", Bradley et al. 2009;
``d(k)`` the frames the camera dropped before file frame ``k``, 0 when none). A flash
``[t, t + w]`` falls into frame k's row y by the overlap of the two intervals.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["FrameClock"]


@dataclass
class FrameClock:
    """``start`` rig s of file frame 0's first row; ``period`` s; ``readout`` s (first → last row);
    ``rows``; ``frames`` in the file; ``drops`` [(file frame, frames missing before it)] in order."""

    start: float
    period: float
    readout: float
    rows: int
    frames: int
    drops: list[tuple[int, int]] = field(default_factory=list)

    @property
    def row_time(self) -> float:
        return self.readout / max(self.rows - 1, 1)

    def true_index(self, k) -> np.ndarray:
        """The camera's frame count (dropped frames included) of file frame(s) ``k``."""
        k = np.asarray(k)
        d = np.zeros(k.shape, dtype=np.int64)
        for frame, count in self.drops:
            d = d + np.where(k >= frame, count, 0)
        return k + d

    def boundary(self, k, y) -> np.ndarray:
        """Exposure boundary b(k, y) (rig s) between file frame k − 1 and k at row(s) y."""
        return self.start + self.true_index(k) * self.period + np.asarray(y, float) * self.row_time

    def frame_span(self, k: int) -> tuple[float, float]:
        """First and last instant any row of file frame k integrates."""
        a = float(self.boundary(k, 0))
        return a, a + self.readout + self.period

    def weights(self, k: int, t: float, width: float) -> np.ndarray:
        """(rows,) fraction of the flash [t, t + width] each row of file frame k holds."""
        y = np.arange(self.rows)
        a = self.boundary(k, y)
        b = a + self.period
        lo = np.maximum(a, t)
        hi = np.minimum(b, t + width)
        return np.clip((hi - lo) / width, 0.0, 1.0)

    def frames_of(self, t: float, width: float) -> list[int]:
        """File frames whose rows hold part of the flash [t, t + width]."""
        out = []
        k0 = int(np.floor((t - self.start - self.readout - self.period) / self.period)) - 2
        k1 = int(np.ceil((t + width - self.start) / self.period)) + 2
        for k in range(max(k0 - sum(c for _, c in self.drops), 0), min(k1 + 1, self.frames)):
            a, b = self.frame_span(k)
            if b > t and a < t + width:
                out.append(k)
        return out

    def file_index(self, k_true: int) -> int | None:
        """The file frame of the camera's frame ``k_true`` (None: dropped, or outside the file)."""
        k = int(k_true)
        for frame, count in self.drops:
            if k >= frame:
                if k < frame + count:
                    return None   # one of the frames missing in the file
                k -= count
        return k if 0 <= k < self.frames else None

    def split(self, t_centre: float) -> tuple[int, float]:
        """(camera frame k, row y) where a flash centred at ``t_centre`` is split between frames
        k − 1 and k (camera frame count, dropped frames included: :meth:`file_index`). ``y`` beyond
        the last row means the flash fell in the blanking and lit frame k − 1 whole."""
        k = int(np.floor((t_centre - self.start) / self.period))
        y = (t_centre - self.start - k * self.period) / self.row_time
        return k, float(y)
