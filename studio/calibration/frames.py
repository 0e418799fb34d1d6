"""Averaging a camera's chart frames: one mean image in code values, with per-pixel spread.

A still chart filmed for a few seconds gives many frames of the same scene; their mean removes
sensor noise and most of the H.264 error, which is what the patch values need (each patch then
has a mean over frames *and* pixels). The mean is taken of *code values* (the camcorder's 8-bit
output scaled to [0, 1]), not of linearised values: the tone curve is what the calibration
estimates, so nothing here may assume it.

Under the rig's strobe every row of a frame integrates exactly one flash (exposure = frame
period = strobe period, see :mod:`studio.synth.strobe`) — except at the ends of a recording,
which start and end dark (a lead-in and tail with sync marks, for strobe synchronisation): there
frames are dark or lit in some rows only. :func:`fully_lit` keeps the frames whose every row saw
a whole flash, judged from per-row brightness alone (no clock fit is needed for a still chart),
and only those are averaged.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from studio.engine.progress import Progress, as_progress

from studio.calibration.errors import ChartFootageError
from studio.session import Session
from studio.session.video import VideoError, VideoReader

__all__ = ["FrameAverage", "average_frames", "chart_video", "chart_video_path", "fully_lit"]

#: rows per band of the brightness profile (noise of a band's mean falls with its pixel count)
BAND_ROWS = 8
#: a band takes part in the lit test when its brightest and darkest frames differ by this many
#: code values (of 255): below it the band is black in every frame or the light never changed
MIN_CONTRAST = 4.0
#: a frame is fully lit when every band reaches this fraction of its brightest frame (above
#: its darkest): a ramp row of a split flash holds a fraction of it, a dark row ≈ 0
LIT_FRACTION = 0.9


@dataclass
class FrameAverage:
    """The mean of a video's frames.

    ``mean``, ``std``: (H, W, 3) float32 code values in [0, 1] — the per-pixel mean over the
    frames and the per-pixel standard deviation between frames (ddof 1; zeros for one frame).
    ``n_frames``: frames averaged (may be fewer than asked: the video was shorter).
    ``asked``: frames asked for (None: all). ``path``: the video. ``camera``: its camera id.
    ``skipped``: frames left out as dark or partly lit (the ends of a strobed recording).
    """

    mean: np.ndarray
    std: np.ndarray
    n_frames: int
    asked: int | None
    path: Path
    camera: str | None = None
    skipped: int = 0

    @property
    def image_size(self) -> tuple[int, int]:
        """(width, height) in px."""
        return int(self.mean.shape[1]), int(self.mean.shape[0])

    def as_uint8(self) -> np.ndarray:
        """(H, W, 3) uint8 RGB of the mean (what an 8-bit detector is given)."""
        return np.clip(np.rint(self.mean * 255.0), 0, 255).astype(np.uint8)


def chart_video_path(session: Session, chart_name: str, camera_id: str) -> Path:
    """The file of ``camera_id``'s recording of chart ``chart_name`` (manifest ``calibration.charts``)."""
    return session.path(chart_video(session, chart_name, camera_id).path)


def chart_video(session: Session, chart_name: str, camera_id: str):
    """The manifest :class:`~studio.session.manifest.Video` of ``camera_id``'s recording of
    chart ``chart_name``; :class:`ChartFootageError` when there is none."""
    captures = [c for c in session.manifest.calibration.charts if c.chart == chart_name]
    if not captures:
        have = sorted({c.chart for c in session.manifest.calibration.charts}) or ["none"]
        raise ChartFootageError(f"the session has no footage of chart {chart_name} (charts filmed: "
                                f"{', '.join(have)}): film the chart with every camera, or measure another chart")
    for cap in captures:
        if camera_id in cap.videos:
            return cap.videos[camera_id]
    raise ChartFootageError(f"camera {camera_id} has no footage of chart {chart_name} (cameras with it: "
                            f"{', '.join(sorted(captures[0].videos))}): film the chart with {camera_id}")


def fully_lit(profiles: np.ndarray) -> np.ndarray:
    """Which frames of a still scene saw a whole flash in every row.

    ``profiles``: (frames, rows) mean code value of each row of each frame. Returns (frames,)
    bool. Rows are grouped in bands of :data:`BAND_ROWS`; a band whose brightest and darkest
    frames differ by less than :data:`MIN_CONTRAST` codes does not vote (black in every frame, or
    steadily lit). With no voting band at all (steady light, or a recording strobed from end to
    end) every frame counts as lit.
    """
    p = np.asarray(profiles, dtype=np.float64)
    n, rows = p.shape
    nb = max(rows // BAND_ROWS, 1)
    bands = p[:, : nb * BAND_ROWS].reshape(n, nb, -1).mean(axis=2) if rows >= BAND_ROWS else p
    hi, lo = bands.max(axis=0), bands.min(axis=0)
    vote = hi - lo >= MIN_CONTRAST
    if not vote.any():
        return np.ones(n, dtype=bool)
    frac = (bands[:, vote] - lo[vote]) / (hi[vote] - lo[vote])
    return frac.min(axis=1) >= LIT_FRACTION


def average_frames(path: str | Path, n_frames: int | None = None, *, start: int = 0, camera: str | None = None,
                   ctx: Progress | None = None) -> FrameAverage:
    """Mean and std of the fully lit frames (:func:`fully_lit`) among frames ``start`` … of a
    video, in code values [0, 1]: the first ``n_frames`` of them (None: all).

    A video shorter than asked gives the frames it has (``n_frames`` of the result says how
    many); a frame that fails to decode ends the video there if at least one frame was read.
    ``ctx`` (a :class:`studio.engine.Progress`) gets progress per frame and may cancel.

    Raises :class:`ChartFootageError` (naming the camera and the file) when the file is missing
    or unreadable, no frame at all could be decoded, or no frame was fully lit.
    """
    ctx = as_progress(ctx)
    path = Path(path)
    who = f"camera {camera}" if camera else "the camera"
    if n_frames is not None and n_frames < 1:
        raise ValueError(f"n_frames must be ≥ 1, got {n_frames}")
    try:
        reader = VideoReader(path, "linear")
    except VideoError as exc:
        raise ChartFootageError(f"chart footage of {who} cannot be read: {exc}") from None
    frames: list[np.ndarray] = []
    with reader:
        stop = len(reader)
        if start >= stop:
            raise ChartFootageError(f"chart footage of {who} ({path}) has {len(reader)} frames; none from "
                                    f"frame {start} on")
        total = stop - start
        try:
            # sequential decoding: one seek, then frame after frame (8-bit codes: 1 byte a sample)
            for frame in reader.frames(start, stop, "gamma"):
                frames.append(np.asarray(frame, dtype=np.uint8))
                ctx.progress(len(frames) / total, f"{camera or path.name}: frame {len(frames)}/{total}")
        except VideoError as exc:
            if not frames:
                raise ChartFootageError(f"chart footage of {who} cannot be decoded: {exc}") from None
    if not frames:
        raise ChartFootageError(f"chart footage of {who} ({path}) gave no frame")
    lit = fully_lit(np.stack([f.mean(axis=(1, 2)) for f in frames]))
    chosen = [f for f, ok in zip(frames, lit) if ok]
    if not chosen:
        raise ChartFootageError(f"chart footage of {who} ({path}): none of its {len(frames)} frames is lit "
                                f"in every row (was the strobe on while the chart was filmed?)")
    if n_frames is not None:
        chosen = chosen[:n_frames]
    count = len(chosen)
    acc = np.zeros(chosen[0].shape, dtype=np.float64)
    acc2 = np.zeros_like(acc)
    for f in chosen:
        x = f.astype(np.float64)
        acc += x
        acc2 += x * x
    mean = acc / count
    var = (acc2 - count * mean * mean) / max(count - 1, 1) if count > 1 else np.zeros_like(mean)
    return FrameAverage((mean / 255.0).astype(np.float32), (np.sqrt(np.maximum(var, 0.0)) / 255.0).astype(np.float32),
                        count, n_frames, path, camera, skipped=len(frames) - int(lit.sum()))
