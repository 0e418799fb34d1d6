"""Frames as every later stage reads them: ``session → recording → flash → camera → linear image``.

A rolling-shutter camera under the strobe records flash ``f`` in the lower rows of frame ``k − 1``
and the upper rows of frame ``k``, with a ramp where the flash is cut between them (Bradley et
al. 2009 §3, thesis §5.3). :class:`FlashReader` assembles from the two decoded frames, linearised
through the camera's tone curve (its radiometric calibration; the nominal curve with a warning
when it has none), one **virtual global-shutter frame** per flash.

Per row ``y`` let ``W_kg(y)`` be the share of pulse ``g`` that frame ``k``'s row holds (from the
fitted clock, :class:`studio.sync.clock.FrameClock`) and ``e_k(y) = Σ_g W_kg(y)`` the row's total
exposure. Under the running strobe every row holds exactly one flash (``e_k = 1``), so in the ramp
rows frame ``k − 1`` holds ``a·L_f + (1 − a)·L_{f−1}`` and frame ``k`` holds
``(1 − a)·L_f + a·L_{f+1}`` (``a = W_{k−1,f}``): summing the two would count the neighbours'
light twice and leave a bright band at the split. The reader combines them as

    L̂_f(y) = Σ_k c_k X_k(y),   c_k = W_kf / Σ_j W_jf·e_j                          (1)

— each frame weighted by the share of flash f it holds, scaled to one flash of exposure. Where one
frame holds the flash whole, (1) is that frame; for an isolated flash (darkness around it) it is
exact; under the running strobe its error is ``a(1 − a)·(L_{f−1} − 2L_f + L_{f+1})``: the
neighbours' linear change cancels, only the scene's acceleration over one period is left — and
no seam, because the weights move smoothly from one frame to the other across the ramp.

``frame.weight`` (H,) is ``Σ_k W_kf``: the share of the flash the frames used hold (1 = the whole
flash); ``frame.purity`` (H,) is the share of (1) that is flash f's own light (``Σ c_k W_kf``;
1 outside the ramp, ≥ ½ in it; the rest is the neighbouring flashes' light at the same pixels).
"""

from __future__ import annotations

import threading
import warnings
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np

from studio.session import Session
from studio.session.video import VideoError, VideoReader
from studio.sync.errors import SyncError, SyncInputError
from studio.sync.events import recording_videos
from studio.sync.result import CameraSync, RecordingSync, SessionSync
from studio.sync.store import load_sync
from studio.sync.tone import CameraTone, camera_tone

__all__ = ["FlashFrame", "FlashReader", "flash_weights"]


@dataclass
class FlashFrame:
    """One camera's virtual global-shutter frame of one flash (module docstring).

    ``linear`` (H, W, 3) float32 camera-linear RGB; ``weight`` (H,) float32 share of the flash the
    frames used hold; ``purity`` (H,) float32 share of the image that is this flash's light;
    ``time_s`` the flash's rising edge (rig s); ``frames`` the file frames combined;
    ``split_row`` the row where the flash splits between them (None: it lit one frame whole).
    """

    recording: str
    flash: int
    camera: str
    linear: np.ndarray
    weight: np.ndarray
    purity: np.ndarray
    time_s: float
    frames: list[int]
    split_row: float | None


def flash_weights(cs: CameraSync, rs: RecordingSync, flash: int) -> tuple[list[int], np.ndarray, np.ndarray, np.ndarray]:
    """The frames and per-row weights that assemble ``flash`` in camera ``cs`` (equation 1).

    Returns (frames, c (n, H) the coefficients of each frame's rows, weight (H,), purity (H,)).
    """
    clock = cs.clock()
    ev = rs.events
    w = ev.width_s
    t_f = float(ev.flashes_s[flash])
    frames = clock.frames_of(t_f, w)
    times, _ = ev.pulses()
    own = np.array([clock.weights(k, t_f, w) for k in frames])                       # W_kf
    total = np.zeros_like(own)
    for j, k in enumerate(frames):
        for tg in times:
            if abs(tg - t_f) < 3 * clock.period + clock.readout:
                total[j] += clock.weights(k, float(tg), w)                            # e_k
    norm = np.sum(own * total, axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        c = np.where(norm > 0, own / norm, 0.0)
    weight = own.sum(axis=0)
    purity = np.sum(c * own, axis=0)
    return frames, c.astype(np.float32), weight.astype(np.float32), purity.astype(np.float32)


class FlashReader:
    """Assembled frames of a synchronised session (interfaces: "Sync").

    ``FlashReader(session)`` loads the stored synchronisation (:func:`studio.sync.load_sync`,
    which raises when there is none) and each camera's tone curve; cameras without a radiometric
    calibration fall back to their nominal curve and a :class:`UserWarning` (also in
    :attr:`warnings`); ``tones`` overrides them per camera (a curve known otherwise: tests and
    benchmarks pass the virtual rig's true curve to separate assembly from tone-curve error).
    Decoded frames are cached per video (a few at a time), so reading the
    flashes of a recording in order decodes each frame once. Thread-safe.
    """

    def __init__(self, session: Session | str, *, cache_frames: int = 4, tones: dict[str, CameraTone] | None = None):
        self.session = session if isinstance(session, Session) else Session.open(session)
        self.sync: SessionSync = load_sync(self.session)
        self._videos = recording_videos(self.session)
        self._tones: dict[str, CameraTone] = dict(tones or {})
        self.warnings: list[str] = []
        self._lock = threading.Lock()
        self._readers: dict[tuple[str, str], tuple[VideoReader, threading.Lock, OrderedDict]] = {}
        self._cache_frames = int(cache_frames)

    # -- what there is ------------------------------------------------------------------------
    def recordings(self) -> list[str]:
        return list(self.sync.recordings)

    def cameras(self, recording: str) -> list[str]:
        """The recording's synced cameras."""
        return [c for c, cs in self.sync[recording].cameras.items() if cs.synced]

    def flashes(self, recording: str) -> list[int]:
        """Flashes assembled in every synced camera of the recording (recorded whole and seen)."""
        return self.sync[recording].flashes()

    def time_s(self, recording: str, flash: int) -> float:
        return float(self.sync[recording].events.flashes_s[flash])

    # -- assembling ---------------------------------------------------------------------------
    def tone(self, camera: str) -> CameraTone:
        with self._lock:
            if camera not in self._tones:
                t = camera_tone(self.session, camera)
                if t.warning:
                    warnings.warn(t.warning, UserWarning, stacklevel=3)
                    self.warnings.append(t.warning)
                self._tones[camera] = t
            return self._tones[camera]

    def _reader(self, recording: str, camera: str):
        key = (recording, camera)
        with self._lock:
            if key not in self._readers:
                try:
                    rel = self._videos[recording][camera]
                except KeyError:
                    raise SyncInputError(f"recording {recording!r} has no video from camera {camera}") from None
                try:
                    r = VideoReader(self.session.path(rel), "linear")
                except VideoError as exc:
                    raise SyncInputError(f"recording {recording!r}, camera {camera}: {exc}") from None
                self._readers[key] = (r, threading.Lock(), OrderedDict())
            return self._readers[key]

    def _frame(self, recording: str, camera: str, k: int) -> np.ndarray:
        reader, lock, cache = self._reader(recording, camera)
        with lock:
            if k in cache:
                cache.move_to_end(k)
                return cache[k]
            try:
                codes = reader.read(k, "gamma")
            except (VideoError, IndexError) as exc:
                raise SyncInputError(f"recording {recording!r}, camera {camera}: frame {k}: {exc}") from None
            cache[k] = codes
            while len(cache) > self._cache_frames:
                cache.popitem(last=False)
            return codes

    def image(self, recording: str, flash: int, camera: str) -> FlashFrame:
        """Camera ``camera``'s virtual global-shutter frame of ``flash`` (module docstring).

        Raises :class:`SyncError` naming the recording, flash and camera when the camera is not
        synced or did not record the flash whole (see :meth:`flashes`).
        """
        rs = self.sync[recording]
        if camera not in rs.cameras:
            raise SyncError(f"recording {recording!r} has no synchronisation of camera {camera}")
        cs = rs.cameras[camera]
        if not cs.synced:
            raise SyncError(f"recording {recording!r}, camera {camera} is not synced ({cs.status}): "
                            + ("; ".join(cs.warnings[-1:]) or "run studio sync"))
        n = int(rs.events.flashes_s.size)
        if not 0 <= flash < n:
            raise SyncError(f"recording {recording!r} has flashes 0…{n - 1}, not {flash}")
        if flash not in cs.flashes:
            status = next((p["status"] for p in cs.pulses if p["label"] == flash), "unknown")
            raise SyncError(f"recording {recording!r}, camera {camera}: flash {flash} cannot be assembled "
                            f"({status})")
        frames, c, weight, purity = flash_weights(cs, rs, flash)
        tone = self.tone(camera)
        acc = None
        for k, ck in zip(frames, c):
            if not np.any(ck):
                continue
            lin = tone.linear(self._frame(recording, camera, k))
            part = lin * ck[:, None, None]
            acc = part if acc is None else acc + part
        if acc is None:
            raise SyncError(f"recording {recording!r}, camera {camera}: flash {flash} holds no light in its frames")
        split = next((p["split_row"] for p in cs.pulses if p["label"] == flash), None)
        return FlashFrame(recording, flash, camera, acc.astype(np.float32), weight, purity,
                          float(rs.events.flashes_s[flash]), frames, split)

    def close(self) -> None:
        with self._lock:
            for r, lock, _ in self._readers.values():
                with lock:
                    r.close()
            self._readers.clear()

    def __enter__(self) -> "FlashReader":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
