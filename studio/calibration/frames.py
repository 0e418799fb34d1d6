"""Averaging a camera's chart frames: one mean image in code values, with per-pixel spread.

A still chart filmed for a few seconds gives many frames of the same scene; their mean removes
sensor noise and most of the H.264 error, which is what the patch values need (each patch then
has a mean over frames *and* pixels). The mean is taken of *code values* (the camcorder's 8-bit
output scaled to [0, 1]), not of linearised values: the tone curve is what the calibration
estimates, so nothing here may assume it.

Under the rig's strobe every row of a frame integrates exactly one flash (exposure = frame
period = strobe period, see :mod:`studio.synth.strobe`), so the chart frames of a still chart
are all full exposures and can be averaged as they are.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from studio.calibration.errors import ChartFootageError
from studio.session import Session
from studio.session.video import VideoError, VideoReader

__all__ = ["FrameAverage", "average_frames", "chart_video_path"]


@dataclass
class FrameAverage:
    """The mean of a video's frames.

    ``mean``, ``std``: (H, W, 3) float32 code values in [0, 1] — the per-pixel mean over the
    frames and the per-pixel standard deviation between frames (ddof 1; zeros for one frame).
    ``n_frames``: frames averaged (may be fewer than asked: the video was shorter).
    ``asked``: frames asked for (None: all). ``path``: the video. ``camera``: its camera id.
    """

    mean: np.ndarray
    std: np.ndarray
    n_frames: int
    asked: int | None
    path: Path
    camera: str | None = None

    @property
    def image_size(self) -> tuple[int, int]:
        """(width, height) in px."""
        return int(self.mean.shape[1]), int(self.mean.shape[0])

    def as_uint8(self) -> np.ndarray:
        """(H, W, 3) uint8 RGB of the mean (what an 8-bit detector is given)."""
        return np.clip(np.rint(self.mean * 255.0), 0, 255).astype(np.uint8)


def chart_video_path(session: Session, chart_name: str, camera_id: str) -> Path:
    """The file of ``camera_id``'s recording of chart ``chart_name`` (manifest ``calibration.charts``)."""
    captures = [c for c in session.manifest.calibration.charts if c.chart == chart_name]
    if not captures:
        have = sorted({c.chart for c in session.manifest.calibration.charts}) or ["none"]
        raise ChartFootageError(f"the session has no footage of chart {chart_name} (charts filmed: "
                                f"{', '.join(have)}): film the chart with every camera, or measure another chart")
    for cap in captures:
        if camera_id in cap.videos:
            return session.path(cap.videos[camera_id].path)
    raise ChartFootageError(f"camera {camera_id} has no footage of chart {chart_name} (cameras with it: "
                            f"{', '.join(sorted(captures[0].videos))}): film the chart with {camera_id}")


def average_frames(path: str | Path, n_frames: int | None = None, *, start: int = 0, camera: str | None = None,
                   ctx=None) -> FrameAverage:
    """Mean and std of frames ``start … start + n_frames − 1`` of a video, in code values [0, 1].

    ``n_frames`` None averages every frame from ``start``. A video shorter than asked gives the
    frames it has (``n_frames`` of the result says how many); a frame that fails to decode ends
    the average there if at least one frame was read. ``ctx`` (a :class:`studio.engine.jobs.JobContext`)
    gets progress per frame and may cancel.

    Raises :class:`ChartFootageError` (naming the camera and the file) when the file is missing
    or unreadable, or no frame at all could be decoded.
    """
    path = Path(path)
    who = f"camera {camera}" if camera else "the camera"
    if n_frames is not None and n_frames < 1:
        raise ValueError(f"n_frames must be ≥ 1, got {n_frames}")
    try:
        reader = VideoReader(path, "linear")
    except VideoError as exc:
        raise ChartFootageError(f"chart footage of {who} cannot be read: {exc}") from None
    acc = acc2 = None
    count = 0
    with reader:
        stop = len(reader) if n_frames is None else min(len(reader), start + n_frames)
        if start >= stop:
            raise ChartFootageError(f"chart footage of {who} ({path}) has {len(reader)} frames; none from "
                                    f"frame {start} on")
        total = stop - start
        try:
            # sequential decoding: one seek, then frame after frame
            for frame in reader.frames(start, stop, "gamma"):
                x = frame.astype(np.float64)
                if acc is None:
                    acc = np.zeros_like(x)
                    acc2 = np.zeros_like(x)
                acc += x
                acc2 += x * x
                count += 1
                if ctx is not None:
                    ctx.progress(count / total, f"{camera or path.name}: frame {count}/{total}")
        except VideoError as exc:
            if count == 0:
                raise ChartFootageError(f"chart footage of {who} cannot be decoded: {exc}") from None
    if count == 0:
        raise ChartFootageError(f"chart footage of {who} ({path}) gave no frame")
    mean = acc / count
    var = (acc2 - count * mean * mean) / max(count - 1, 1) if count > 1 else np.zeros_like(mean)
    return FrameAverage((mean / 255.0).astype(np.float32), (np.sqrt(np.maximum(var, 0.0)) / 255.0).astype(np.float32),
                        count, n_frames, path, camera)
