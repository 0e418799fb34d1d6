"""Global-shutter frames of each flash, assembled from a virtual session's decoded videos with the
ground truth's timelines — a **test and benchmark helper** for the geometry stages.

The pipeline reads flashes through the synchronisation's ``studio.sync.FlashReader`` (which
estimates the timelines from the footage); this helper knows them from the truth instead, so
reconstruction can be measured on real decoded H.264 frames — sensor noise, 8-bit tone curve,
compression — with synchronisation taken out of the error budget. It has the same interface
(``flashes``, ``image`` → ``linear``, ``weight``, ``time_s``).

Assembly (thesis §5.3; Bradley et al. 2009): with the shutter open all frame long, row ``y`` of
every frame integrates exactly one strobe period, and a flash ``f`` lands in the rows of the one
or two frames whose windows contain it, with per-row weights ``w_k(y)`` (summing to 1 when the
whole flash was recorded). A row of a frame that holds part of flash ``f`` holds the rest of its
period from the neighbouring flash, 33 ms away; taking the scene as still over that time, each
such row is an image of flash ``f``, and the estimate is their weighted mean
``Σ_k w_k(y)·frame_k(y) / Σ_k w_k(y)``. ``weight`` is ``Σ_k w_k(y)``.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass

import numpy as np

__all__ = ["FlashFrame", "TruthFlashReader"]


@dataclass
class FlashFrame:
    """``linear`` (H, W, 3) float32 camera-linear RGB; ``weight`` (H,) float32 per-row share of the
    flash that went into it (1 = the whole flash); ``time_s`` the flash's rig time."""

    linear: np.ndarray
    weight: np.ndarray
    time_s: float


class TruthFlashReader:
    """Flash frames of a virtual session (see the module docstring).

    ``tone`` "truth" decodes with each camera's true tone curve (a perfect radiometric
    calibration); "nominal" with the manifest's nominal curve (BT.709).
    """

    def __init__(self, session, truth, tone: str = "truth", cache_frames: int = 6):
        self.session = session
        self.truth = truth
        self.tone = tone
        self._readers: dict[tuple[str, str], object] = {}
        self._cache: OrderedDict = OrderedDict()
        self._cache_size = int(cache_frames) * 8

    def _reader(self, recording: str, cam_id: str):
        key = (recording, cam_id)
        if key not in self._readers:
            tone = self.truth.camera(cam_id).tone if self.tone == "truth" else None
            self._readers[key] = self.session.video(recording, cam_id, tone)
        return self._readers[key]

    def _frame(self, recording: str, cam_id: str, k: int) -> np.ndarray:
        key = (recording, cam_id, k)
        if key in self._cache:
            self._cache.move_to_end(key)
            return self._cache[key]
        img = self._reader(recording, cam_id).read(k, "linear").astype(np.float32)
        self._cache[key] = img
        while len(self._cache) > self._cache_size:
            self._cache.popitem(last=False)
        return img

    def _weights(self, recording: str, cam_id: str, flash: int) -> dict[int, np.ndarray]:
        tl = self.truth.timeline(recording, cam_id)
        tf = float(self.truth.flash_times(recording)[flash])
        width = self.truth.flash_width(recording)
        return {k: tl.weights(k, tf, width) for k in tl.frames_touched(tf, width)}

    def flashes(self, recording: str) -> list[int]:
        """Flashes recorded whole (every row's weight ≥ 0.999) by every camera of the recording."""
        cams = list(self.truth.recordings[recording]["timelines"])
        out = []
        for f in range(len(self.truth.flash_times(recording))):
            if all(sum(self._weights(recording, c, f).values(), np.zeros(1)).min() >= 0.999 for c in cams):
                out.append(f)
        return out

    def image(self, recording: str, flash: int, camera_id: str) -> FlashFrame:
        """The global-shutter frame of ``flash`` seen by ``camera_id``."""
        weights = {k: w for k, w in self._weights(recording, camera_id, flash).items() if w.any()}
        if not weights:
            raise ValueError(f"{recording}: camera {camera_id} recorded no part of flash {flash}")
        acc = None
        total = None
        for k, w in weights.items():
            frame = self._frame(recording, camera_id, k)
            term = w[:, None, None].astype(np.float32) * frame
            acc = term if acc is None else acc + term
            total = w.astype(np.float32) if total is None else total + w.astype(np.float32)
        linear = acc / np.maximum(total, 1e-6)[:, None, None]
        return FlashFrame(linear.astype(np.float32), total.astype(np.float32),
                          float(self.truth.flash_times(recording)[flash]))

    def close(self) -> None:
        for r in self._readers.values():
            r.close()
        self._readers.clear()
        self._cache.clear()
