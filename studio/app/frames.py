"""Frames of a session's videos for a viewer, decoded off the caller's thread.

:class:`FrameServer` keeps one video open on a thread of its own and answers the latest request
only (a scrub that outruns the decoder skips the frames in between); playing forward reads
sequentially instead of seeking. Each answer carries the frame (H, W, 3) uint8 and its row profile
(H,) — the mean code value of every row, which shows the strobe: under a rolling shutter a flash
that falls mid-readout lights only the rows read after it (Bradley et al. 2009), so a split frame's
profile steps where the flash began, and the dark lead-in and tail of a take read near black.

``frame_ready(path, index, frame, profile)`` and ``failed(path, message)`` (psygnal) fire on the
server's thread: a GUI hops to its own (the session browser does, with a queued Qt signal).
"""

from __future__ import annotations

import threading
from pathlib import Path

import numpy as np
from psygnal import Signal

__all__ = ["FrameServer", "row_profile"]


def row_profile(frame: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8 → (H,) mean code value per row, in [0, 255] (BT.709 luma weights)."""
    f = np.asarray(frame, dtype=np.float32)
    return f[..., :3].mean(axis=1) @ np.array([0.2126, 0.7152, 0.0722], np.float32)


class FrameServer:
    frame_ready = Signal(str, int, object, object)
    failed = Signal(str, str)

    def __init__(self) -> None:
        self._want: tuple[str, int] | None = None
        self._cond = threading.Condition()
        self._stop = False
        self._reader = None
        self._path: str | None = None
        self._next: int | None = None   # the index a sequential read would give
        self._iter = None
        self.frame_counts: dict[str, int] = {}
        self._thread = threading.Thread(target=self._run, name="frame-server", daemon=True)
        self._thread.start()

    def request(self, path: str | Path, index: int) -> None:
        """Ask for frame ``index`` of ``path`` (replaces any request not yet served)."""
        with self._cond:
            self._want = (str(path), int(index))
            self._cond.notify()

    def close(self) -> None:
        with self._cond:
            self._stop = True
            self._cond.notify()
        self._thread.join(2.0)

    def _run(self) -> None:
        while True:
            with self._cond:
                while self._want is None and not self._stop:
                    self._cond.wait()
                if self._stop:
                    break
                path, index = self._want
                self._want = None
            try:
                frame = self._read(path, index)
            except Exception as exc:  # noqa: BLE001 — a damaged video is reported, never kills the thread
                self._close_reader()
                self.failed.emit(path, f"{type(exc).__name__}: {exc}")
                continue
            self.frame_ready.emit(path, index, frame, row_profile(frame))
        self._close_reader()

    def _read(self, path: str, index: int) -> np.ndarray:
        from studio.session.video import VideoReader

        if path != self._path:
            self._close_reader()
            self._reader = VideoReader(path)
            self._path = path
            self.frame_counts[path] = len(self._reader)
        n = len(self._reader)
        index = min(max(index, 0), n - 1)
        if self._iter is not None and index == self._next:
            frame = next(self._iter)            # playing: the next frame without a seek
        else:
            self._iter = self._reader.frames(index, n, "gamma")
            frame = next(self._iter)
        self._next = index + 1 if index + 1 < n else None
        if self._next is None:
            self._iter = None
        return np.asarray(frame, dtype=np.uint8)

    def _close_reader(self) -> None:
        if self._reader is not None:
            try:
                self._reader.close()
            except Exception:
                pass
        self._reader, self._path, self._iter, self._next = None, None, None, None
