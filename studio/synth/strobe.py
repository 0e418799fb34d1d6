"""Strobe lighting seen through rolling shutters (Bradley et al. 2009; thesis §5.3).

Consumer camcorders expose their rows one after another (rolling shutter): row ``y`` of frame
``k`` of a camera integrates light during

    [s_k + y·τ, s_k + y·τ + E],   s_k = start + k·T,   τ = readout / (rows − 1)

(T the frame period, E the exposure, here the whole frame: "shutter open all frame long").
Under strobed LEDs the only light is the flashes, pulses ``[t_f, t_f + w]`` at the strobe
period: each row records the fraction of each pulse that falls in its window. A flash therefore
lands in the *lower* rows of frame k−1 and the *upper* rows of frame k, with a ramp of
``w/τ`` rows where the pulse is cut between the two; in linear intensity the two parts sum to the
full exposure of that flash (thesis Fig. 5.1), which is how a global-shutter image of every flash
is recovered (Bradley et al. 2009, "Synchronization and rolling shutter compensation for
consumer video camera arrays", CVPR workshops, §3).

:class:`ShutterTimeline` gives, per frame, which flashes it sees and with which per-row weights;
:class:`FrameComposer` accumulates flash images into frames as the flashes are rendered in time
order, and hands back each frame as soon as no later flash can touch it — so a take streams
frame by frame in constant memory.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["ShutterTimeline", "FrameComposer", "pulse_overlap"]


def pulse_overlap(win_start, win_end, pulse_start: float, pulse_width: float) -> np.ndarray:
    """Fraction in [0, 1] of the pulse [pulse_start, pulse_start + width] inside each window."""
    a = np.maximum(win_start, pulse_start)
    b = np.minimum(win_end, pulse_start + pulse_width)
    return np.clip((b - a) / pulse_width, 0.0, 1.0)


@dataclass
class ShutterTimeline:
    """One camera's recording: frame timing and rolling shutter (times in rig seconds)."""

    start: float            # exposure start of row 0 of frame 0
    frame_period: float
    frames: int
    rows: int
    readout: float          # row 0 → last row delay
    exposure: float         # per-row integration time

    @property
    def row_time(self) -> float:
        return self.readout / max(self.rows - 1, 1)

    def frame_start(self, k: int) -> float:
        return self.start + k * self.frame_period

    def window(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """Per-row exposure windows (start, end) (rows,) of frame k."""
        s = self.frame_start(k) + np.arange(self.rows) * self.row_time
        return s, s + self.exposure

    def frame_span(self, k: int) -> tuple[float, float]:
        """First and last instant any row of frame k integrates."""
        s = self.frame_start(k)
        return s, s + self.readout + self.exposure

    def weights(self, k: int, flash_time: float, width: float) -> np.ndarray:
        """Per-row fraction (rows,) of the flash at ``flash_time`` recorded in frame k."""
        a, b = self.window(k)
        return pulse_overlap(a, b, flash_time, width)

    def frames_touched(self, flash_time: float, width: float) -> range:
        """Frames whose rows can record the flash."""
        lo = int(np.floor((flash_time - self.start - self.readout - self.exposure) / self.frame_period))
        hi = int(np.floor((flash_time + width - self.start) / self.frame_period))
        return range(max(lo, 0), min(hi, self.frames - 1) + 1)

    def split_row(self, k: int, flash_time: float, width: float) -> float:
        """Row where the flash's pulse centre splits frame k−1 (below) from frame k (above)."""
        return (flash_time + width / 2 - self.frame_start(k)) / self.row_time

    def to_dict(self) -> dict:
        return {"start": self.start, "frame_period": self.frame_period, "frames": self.frames,
                "rows": self.rows, "readout": self.readout, "exposure": self.exposure}

    @classmethod
    def from_dict(cls, d: dict) -> "ShutterTimeline":
        return cls(float(d["start"]), float(d["frame_period"]), int(d["frames"]), int(d["rows"]),
                   float(d["readout"]), float(d["exposure"]))


@dataclass
class FrameComposer:
    """Accumulates flash images into one camera's frames, in time order.

    Call :meth:`add` with every flash (in increasing time) and its linear image; it returns the
    frames completed so far (index, linear image) — those whose last row ended before this flash.
    :meth:`finish` returns the rest. ``ambient`` is a steady linear image added to every frame
    (default none: the studio is dark between flashes). ``shape`` (rows, columns, channels) sizes
    the frames no flash reaches (the dark lead-in and tail of a recording); without it they are
    sized from the first flash image.
    """

    timeline: ShutterTimeline
    width: float
    ambient: np.ndarray | float = 0.0
    shape: tuple[int, ...] | None = None
    _acc: dict[int, np.ndarray] = field(default_factory=dict)
    _next: int = 0
    _like: np.ndarray | None = None

    def _frame(self, k: int, like: np.ndarray) -> np.ndarray:
        if self._like is None:
            self._like = np.zeros_like(like, dtype=np.float32)
        if k not in self._acc:
            self._acc[k] = np.zeros_like(like, dtype=np.float32)
        return self._acc[k]

    def add(self, flash_time: float, image: np.ndarray) -> list[tuple[int, np.ndarray]]:
        done = self._complete_before(flash_time)
        for k in self.timeline.frames_touched(flash_time, self.width):
            w = self.timeline.weights(k, flash_time, self.width)
            if not w.any():
                continue
            acc = self._frame(k, image)
            rows = np.nonzero(w)[0]
            acc[rows] += w[rows, None, None].astype(np.float32) * image[rows]
        return done

    def _complete_before(self, t: float) -> list[tuple[int, np.ndarray]]:
        out = []
        while self._next < self.timeline.frames and self.timeline.frame_span(self._next)[1] < t:
            out.append(self._pop(self._next))
            self._next += 1
        return out

    def _pop(self, k: int) -> tuple[int, np.ndarray]:
        img = self._acc.pop(k, None)
        if img is None:  # no flash reached this frame (strobe not yet on, or off): only ambient light
            if self._like is not None:
                img = self._like.copy()
            elif self.shape is not None:
                img = np.zeros(self.shape, dtype=np.float32)
            else:
                raise RuntimeError(f"frame {k} came before any flash: nothing to size it from")
        return k, img + self.ambient

    def finish(self) -> list[tuple[int, np.ndarray]]:
        out = []
        while self._next < self.timeline.frames:
            out.append(self._pop(self._next))
            self._next += 1
        return out

    def needs_flashes_until(self) -> float:
        """The last instant the recording integrates (flashes must run until then)."""
        return self.timeline.frame_span(self.timeline.frames - 1)[1]
