"""H.264 video files: a writer for the virtual rig, and the common reader of every stage.

Both use PyAV (FFmpeg). Videos are 8-bit RGB frames stored as H.264 (libx264) in MP4, YUV 4:2:0,
limited range, BT.709 matrix, as consumer camcorders record (AVCHD is H.264 4:2:0, BT.709).
The reader converts back with the matrix the stream declares (BT.709 when it declares none).

:class:`VideoReader` gives frames as ``uint8`` code values (``"gamma"``, shape (h, w, 3)) or as
linear float32 values through a :class:`~studio.core.transfer.ToneCurve` (``"linear"``),
per-frame timestamps in seconds of the file's own clock, random access (``reader[i]``, seeks to
the keyframe before and decodes forward) and fast sequential iteration.
"""

from __future__ import annotations

import fractions
from pathlib import Path
from typing import Iterator

import numba
import numpy as np

from studio.session.atomic import atomic_path
from studio.core.transfer import ToneCurve, tone_curve

__all__ = ["VideoWriter", "VideoReader", "VideoError", "frame_rate_fraction", "rgb_to_yuv420", "yuv420_to_rgb"]

_BT709 = 1  # AVCOL_SPC_BT709 / AVCOL_PRI_BT709 / AVCOL_TRC_BT709
_MPEG_RANGE = 1  # AVCOL_RANGE_MPEG (limited, 16-235)


class VideoError(ValueError):
    """A video that cannot be written or read as asked (names the file and the problem)."""


# BT.709 luma coefficients (ITU-R BT.709-6, Table 3 item 3.2) and limited-range quantisation
# (8-bit: Y 16..235, Cb/Cr 16..240). The conversion is done here, in float with rounding,
# rather than by swscale: its default fixed-point path with 4:2:0 chroma biases every channel
# by −1…−2 codes (measured), i.e. several % in linear light, which would corrupt radiometry.
_KR, _KB = 0.2126, 0.0722
_KG = 1.0 - _KR - _KB


def rgb_to_yuv420(rgb: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8 full-range RGB → (H·3/2, W) uint8 planar YUV 4:2:0, BT.709 limited range.

    Chroma is the mean of each 2 × 2 block (centre-sited).
    """
    h, w = rgb.shape[:2]
    out = np.empty((h * 3 // 2, w), np.uint8)
    _rgb_to_yuv420(np.ascontiguousarray(rgb), out)
    return out


@numba.njit(cache=True, nogil=True)
def _rgb_to_yuv420(rgb, out):
    h, w = rgb.shape[0], rgb.shape[1]
    kg = 1.0 - _KR - _KB
    sb, sr = 1.0 / (2.0 * (1.0 - _KB)), 1.0 / (2.0 * (1.0 - _KR))
    q = h // 4
    half_w = w // 2
    for i in range(0, h, 2):
        for j in range(0, w, 2):
            cb = 0.0
            cr = 0.0
            for di in range(2):
                for dj in range(2):
                    r = rgb[i + di, j + dj, 0] / 255.0
                    g = rgb[i + di, j + dj, 1] / 255.0
                    b = rgb[i + di, j + dj, 2] / 255.0
                    y = _KR * r + kg * g + _KB * b
                    out[i + di, j + dj] = min(max(np.rint(16.0 + 219.0 * y), 0.0), 255.0)
                    cb += (b - y) * sb
                    cr += (r - y) * sr
            k = (i // 2) * half_w + j // 2       # index in the quarter-size chroma plane
            out[h + k // w, k % w] = min(max(np.rint(128.0 + 224.0 * cb / 4.0), 0.0), 255.0)
            out[h + q + k // w, k % w] = min(max(np.rint(128.0 + 224.0 * cr / 4.0), 0.0), 255.0)


def yuv420_to_rgb(yuv: np.ndarray, full_range: bool = False) -> np.ndarray:
    """Inverse of :func:`rgb_to_yuv420` ((H·3/2, W) uint8 → (H, W, 3) uint8); chroma upsampled
    bilinearly (centre-sited)."""
    import cv2

    h = yuv.shape[0] * 2 // 3
    w = yuv.shape[1]
    q = h // 4
    yp = yuv[:h].astype(np.float32)
    cb = yuv[h:h + q].reshape(h // 2, w // 2).astype(np.float32)
    cr = yuv[h + q:].reshape(h // 2, w // 2).astype(np.float32)
    cb = cv2.resize(cb, (w, h), interpolation=cv2.INTER_LINEAR)
    cr = cv2.resize(cr, (w, h), interpolation=cv2.INTER_LINEAR)
    if full_range:
        y, cb, cr = yp / 255.0, (cb - 128.0) / 255.0, (cr - 128.0) / 255.0
    else:
        y, cb, cr = (yp - 16.0) / 219.0, (cb - 128.0) / 224.0, (cr - 128.0) / 224.0
    r = y + 2.0 * (1.0 - _KR) * cr
    b = y + 2.0 * (1.0 - _KB) * cb
    g = (y - _KR * r - _KB * b) / _KG
    rgb = np.stack([r, g, b], axis=-1)
    return np.clip(np.rint(rgb * 255.0), 0, 255).astype(np.uint8)


def frame_rate_fraction(rate: float | fractions.Fraction) -> fractions.Fraction:
    """Exact rational frame rate: 29.97 → 30000/1001, 59.94 → 60000/1001, else limited to /1001."""
    if isinstance(rate, fractions.Fraction):
        return rate
    for base in (24, 30, 60, 120):
        if abs(rate - base * 1000 / 1001) < 5e-3:
            return fractions.Fraction(base * 1000, 1001)
    return fractions.Fraction(rate).limit_denominator(1001)


class VideoWriter:
    """Write RGB uint8 frames to an H.264 MP4, atomically (the file appears when closed).

    Parameters
    ----------
    path : target ``.mp4`` file.
    width, height : frame size in pixels (even numbers: 4:2:0 chroma).
    frame_rate : frames per second (29.97 is stored as 30000/1001).
    crf : x264 constant rate factor (0 lossless .. 51; 18 ≈ visually lossless, 23 default).
    gop : keyframe interval in frames (shorter = faster seeks, larger files).
    preset : x264 speed preset.
    lookahead : x264 rate-control lookahead in frames.
    """

    def __init__(self, path: str | Path, width: int, height: int, frame_rate: float, *,
                 crf: int = 18, gop: int = 30, preset: str = "veryfast", threads: int = 1,
                 lookahead: int = 4, metadata: dict[str, str] | None = None):
        import av

        if width % 2 or height % 2 or width <= 0 or height <= 0:
            raise VideoError(f"{path}: H.264 4:2:0 needs even positive width and height, got {width}×{height}")
        self.path = Path(path)
        self.width, self.height = int(width), int(height)
        self.frames = 0
        self._atomic = atomic_path(self.path)
        self._tmp = self._atomic.__enter__()
        try:
            self._container = av.open(str(self._tmp), mode="w", format="mp4")
            for k, v in (metadata or {}).items():
                self._container.metadata[k] = str(v)
            s = self._container.add_stream("libx264", rate=frame_rate_fraction(frame_rate))
            s.width, s.height, s.pix_fmt = self.width, self.height, "yuv420p"
            # a short rate-control lookahead, like a camcorder's hardware encoder (and 30 % less
            # memory per 1080p stream than x264's default of 10 frames at this preset)
            s.options = {"crf": str(int(crf)), "preset": preset, "g": str(int(gop)),
                         "bf": "0", "threads": str(int(threads)), "x264-params": f"rc-lookahead={int(lookahead)}"}
            cc = s.codec_context
            cc.colorspace, cc.color_primaries, cc.color_trc, cc.color_range = _BT709, _BT709, _BT709, _MPEG_RANGE
            self._stream = s
        except BaseException as exc:
            self._atomic.__exit__(type(exc), exc, exc.__traceback__)
            raise

    def write(self, rgb: np.ndarray) -> None:
        """Append one frame: (height, width, 3) uint8 RGB code values."""
        import av

        a = np.asarray(rgb)
        if a.shape != (self.height, self.width, 3) or a.dtype != np.uint8:
            raise VideoError(f"{self.path}: frame must be ({self.height}, {self.width}, 3) uint8, "
                             f"got {a.shape} {a.dtype}")
        frame = av.VideoFrame.from_ndarray(rgb_to_yuv420(a), format="yuv420p")
        frame.colorspace, frame.color_range = _BT709, _MPEG_RANGE
        frame.pts = self.frames
        for packet in self._stream.encode(frame):
            self._container.mux(packet)
        self.frames += 1

    def close(self) -> None:
        """Flush the encoder, finish the file and move it into place."""
        if self._container is None:
            return
        try:
            for packet in self._stream.encode():
                self._container.mux(packet)
            self._container.close()
        except BaseException as exc:
            self._container = None
            self._atomic.__exit__(type(exc), exc, exc.__traceback__)
            raise
        self._container = None
        if self.frames == 0:
            err = VideoError(f"{self.path}: no frames were written")
            self._atomic.__exit__(VideoError, err, None)
            raise err
        self._atomic.__exit__(None, None, None)

    def abort(self) -> None:
        """Drop the file being written (the target is left as it was)."""
        if self._container is not None:
            try:
                self._container.close()
            except Exception:
                pass
            self._container = None
            err = VideoError("aborted")
            self._atomic.__exit__(VideoError, err, None)

    def __enter__(self) -> "VideoWriter":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()


_SPACES = {1: "ITU709", 5: "ITU601", 6: "SMPTE170M", 7: "SMPTE240M", 9: "ITU709"}


class VideoReader:
    """Decode a video file: frames by index, timestamps, seek.

    ``tone`` is the curve used for ``linear`` frames (a :class:`ToneCurve` or a nominal name;
    default BT.709). The reader keeps the file open; use it as a context manager or call
    :meth:`close`.
    """

    def __init__(self, path: str | Path, tone: ToneCurve | str = "bt709"):
        import av

        self.path = Path(path)
        if not self.path.is_file():
            raise VideoError(f"{self.path}: no such video file")
        try:
            self._container = av.open(str(self.path), mode="r")
        except av.error.FFmpegError as exc:
            raise VideoError(f"{self.path}: not a readable video ({exc})") from None
        if not self._container.streams.video:
            self._container.close()
            raise VideoError(f"{self.path}: contains no video stream")
        self._stream = self._container.streams.video[0]
        self._stream.thread_type = "AUTO"
        cc = self._stream.codec_context
        self.width, self.height = int(cc.width), int(cc.height)
        self.frame_rate = float(self._stream.average_rate or self._stream.guessed_rate or 0)
        self.time_base = self._stream.time_base
        self.tone = tone_curve(tone) if isinstance(tone, str) else tone
        self._lut = self.tone.decode_lut8()
        self._reformatter = av.video.reformatter.VideoReformatter()
        self._pts = self._scan_pts()
        self._iter: Iterator | None = None
        self._next_index = None

    def _scan_pts(self) -> np.ndarray:
        """Presentation timestamps of every frame (from the packets; no decoding)."""
        import av

        try:
            pts = [p.pts for p in self._container.demux(self._stream) if p.pts is not None and p.size]
            self._container.seek(0, stream=self._stream)
        except av.error.FFmpegError as exc:
            self._container.close()
            raise VideoError(f"{self.path}: the container is damaged ({exc})") from None
        if not pts:
            raise VideoError(f"{self.path}: the video has no frames")
        return np.array(sorted(pts), dtype=np.int64)

    # -- properties --------------------------------------------------------------------------
    def __len__(self) -> int:
        return int(self._pts.size)

    @property
    def frame_count(self) -> int:
        return len(self)

    @property
    def timestamps(self) -> np.ndarray:
        """(frames,) float64 seconds of every frame on the file's clock (first frame ≈ 0)."""
        return self._pts.astype(np.float64) * float(self.time_base)

    @property
    def resolution(self) -> tuple[int, int]:
        return self.width, self.height

    # -- decoding ----------------------------------------------------------------------------
    def _convert(self, frame, mode: str) -> np.ndarray:
        space = _SPACES.get(int(frame.colorspace or 0), "ITU709")
        full = int(frame.color_range or 0) == 2 or frame.format.name == "yuvj420p"
        if frame.format.name in ("yuv420p", "yuvj420p") and space == "ITU709":
            rgb = yuv420_to_rgb(frame.to_ndarray(), full_range=full)
        else:  # other layouts and matrices: swscale, with accurate rounding and full chroma
            from av.video.reformatter import Interpolation

            flags = (Interpolation.AREA | Interpolation.ACCURATE_RND | Interpolation.FULL_CHR_H_INT
                     | Interpolation.FULL_CHR_H_INP)
            rgb = self._reformatter.reformat(frame, format="rgb24", src_colorspace=space, dst_colorspace=space,
                                             src_color_range="JPEG" if full else "MPEG",
                                             dst_color_range="JPEG", interpolation=flags).to_ndarray()
        if mode == "gamma":
            return rgb
        if mode == "linear":
            return self._lut[rgb]
        raise ValueError(f"mode must be 'gamma' or 'linear', got {mode!r}")

    def _decode_from(self, index: int) -> Iterator:
        target = int(self._pts[index])
        self._container.seek(target, stream=self._stream, backward=True, any_frame=False)
        for frame in self._container.decode(self._stream):
            if frame.pts is None or frame.pts < target:
                continue
            yield frame

    def read(self, index: int, mode: str = "gamma") -> np.ndarray:
        """Frame ``index`` (negative counts from the end) as uint8 (gamma) or float32 (linear)."""
        n = len(self)
        i = index + n if index < 0 else index
        if not 0 <= i < n:
            raise IndexError(f"{self.path}: frame {index} out of range (0..{n - 1})")
        import av

        try:
            if self._iter is None or self._next_index != i:
                self._iter = self._decode_from(i)
            frame = next(self._iter)
        except StopIteration:
            self._iter = None
            raise VideoError(f"{self.path}: frame {i} could not be decoded") from None
        except av.error.FFmpegError as exc:
            # FFmpeg's errors (a garbled H.264 payload in an intact container: InvalidDataError)
            # are the reader's to name; every caller handles VideoError
            self._iter = None
            raise VideoError(f"{self.path}: frame {i} could not be decoded: the video data is "
                             f"damaged ({exc})") from None
        self._next_index = i + 1
        return self._convert(frame, mode)

    def __getitem__(self, index: int) -> np.ndarray:
        return self.read(index)

    def frames(self, start: int = 0, stop: int | None = None, mode: str = "gamma") -> Iterator[np.ndarray]:
        """Frames ``start..stop-1`` in order (decoded sequentially)."""
        stop = len(self) if stop is None else min(stop, len(self))
        for i in range(start, stop):
            yield self.read(i, mode)

    def __iter__(self) -> Iterator[np.ndarray]:
        return self.frames()

    def close(self) -> None:
        self._iter = None
        self._container.close()

    def __enter__(self) -> "VideoReader":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
