"""Per-row brightness of every frame of a video, in linear light: the signal strobe
synchronisation reads.

Under strobed light a rolling-shutter row integrates the flashes that fall in its exposure window
(:mod:`studio.synth.strobe`), so the mean linear value of a row, frame after frame, tells which
flashes (and which part of a flash) the row saw. The mean is taken in *linear* values (through the
camera's tone curve, :mod:`studio.sync.tone`), where the parts of a split flash add up.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numba
import numpy as np

from studio.session.video import VideoError, VideoReader
from studio.sync.errors import SyncInputError
from studio.sync.tone import CameraTone

__all__ = ["RowProfiles", "row_profiles"]


@dataclass
class RowProfiles:
    """``rows`` (frames, height) float32: mean linear value (mean of R, G, B over the columns) of
    every row of every frame; ``pts_s`` (frames,) the frames' timestamps in the file (s).
    ``decode_error``: why decoding stopped early (None when every frame decoded)."""

    recording: str
    camera: str
    path: Path
    rows: np.ndarray
    pts_s: np.ndarray
    width: int
    decode_error: str | None = None

    @property
    def frames(self) -> int:
        return int(self.rows.shape[0])

    @property
    def height(self) -> int:
        return int(self.rows.shape[1])


def row_profiles(path: str | Path, tone: CameraTone, *, recording: str = "", camera: str = "",
                 progress=None) -> RowProfiles:
    """Decode ``path`` frame by frame and return its :class:`RowProfiles`.

    ``progress(fraction)`` is called per frame (it may raise to cancel). A file that cannot be
    opened or gives no frame raises :class:`SyncInputError` naming the recording and camera; a
    file that breaks part way keeps the frames before the break (``decode_error`` says where).
    """
    path = Path(path)
    who = f"recording {recording!r}, camera {camera}"
    try:
        reader = VideoReader(path, "linear")
    except VideoError as exc:
        raise SyncInputError(f"{who}: the video cannot be read ({exc}); re-copy it from the camera "
                             "or leave the camera out") from None
    rows: list[np.ndarray] = []
    error = None
    with reader:
        n = len(reader)
        pts = reader.timestamps
        lut = tone.lut
        try:
            for i, frame in enumerate(reader.frames(0, n, "gamma")):
                rows.append(_row_means(np.ascontiguousarray(frame), lut))
                if progress is not None:
                    progress((i + 1) / n)
        except VideoError as exc:
            error = f"decoding stopped at frame {len(rows)} of {n}: {exc}"
        except Exception as exc:  # PyAV raises its own errors on damaged packets
            if type(exc).__module__.startswith("av"):
                error = f"decoding stopped at frame {len(rows)} of {n}: {exc}"
            else:
                raise
    if not rows:
        raise SyncInputError(f"{who}: no frame of {path} could be decoded ({error}); re-copy the video "
                             "from the camera or leave the camera out")
    return RowProfiles(recording, camera, path, np.stack(rows), pts[:len(rows)], int(reader.width), error)


@numba.njit(cache=True, nogil=True)
def _row_means(rgb, lut):
    """(H,) float32 mean over columns and channels of the linear values of (H, W, 3) uint8 codes
    through the per-channel table ``lut`` (256, 3)."""
    h, w = rgb.shape[0], rgb.shape[1]
    out = np.empty(h, np.float32)
    for i in range(h):
        acc = 0.0
        for j in range(w):
            acc += lut[rgb[i, j, 0], 0] + lut[rgb[i, j, 1], 1] + lut[rgb[i, j, 2], 2]
        out[i] = acc / (3.0 * w)
    return out
