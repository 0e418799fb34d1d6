"""The board detections of one camera in one board recording, cached in the session.

:func:`studio.calibration.geometric.pipeline.detect_session` decodes every flash of every board
recording and detects the ChArUco corners (:mod:`.detect`): most of a geometric calibration's
time. Each (recording, camera)'s detections are kept through :class:`studio.calibration.cache.MeasurementCache`
(kind ``"board"``, one ``.npz`` per recording and camera) under a key made of

* the bytes of the camera's board video and of the recording's synchronisation file
  (``sync/<recording>.json``: which frames make which flash, and the rows' purity),
* the tone curve the frames are linearised with (its 256 × 3 table's SHA-256: a new radiometric
  calibration changes the grey image the detector sees),
* the board description, the flashes read and :data:`VERSION`.

Stored arrays: every view's corners concatenated (``ids`` (N,), ``image_points`` (N, 2) px,
``object_points`` (N, 3) mm) with ``counts`` (V,) corners per view, ``views`` (V,) names,
``markers`` (V,) marker counts, ``notes`` (V,) and the per-view extras and the frames' read errors
as JSON metadata.
"""

from __future__ import annotations

import hashlib

import numpy as np

from studio.calibration.cache import MeasurementCache
from studio.calibration.geometric.detect import BoardDetection
from studio.session import Session

__all__ = ["VERSION", "BoardCache"]

#: version of the board measurement (frame assembly as read here, grey conversion, detection,
#: purity rule): bump it when what they compute from the same inputs changes
VERSION = 1


class BoardCache:
    """Cached detections per (recording, camera) of one session."""

    def __init__(self, session: Session):
        self.session = session
        self.store = MeasurementCache(session, "board", VERSION)

    def key(self, recording: str, camera: str, video: str, board: dict, flashes: list[int], lut: np.ndarray) -> str:
        from studio.sync.store import sync_path

        tone = hashlib.sha256(np.ascontiguousarray(lut, dtype=np.float32).tobytes()).hexdigest()
        return self.store.key([video, sync_path(recording)],
                              {"recording": recording, "camera": camera, "board": board,
                               "flashes": [int(f) for f in flashes], "tone_lut_sha256": tone})

    def load(self, recording: str, camera: str, key: str) -> tuple[list[BoardDetection], list[str]] | None:
        """The detections (in flash order) and the frames' read errors, or None (not cached)."""
        hit = self.store.load(f"{recording}-{camera}", key)
        if hit is None:
            return None
        a, meta = hit
        ends = np.cumsum(a["counts"])
        starts = ends - a["counts"]
        dets = [BoardDetection(a["ids"][s:e].astype(np.int32), a["image_points"][s:e].astype(np.float64),
                               a["object_points"][s:e].astype(np.float64), int(a["markers"][i]), str(a["views"][i]),
                               str(a["notes"][i]), tuple(int(v) for v in meta["size"]), dict(meta["extras"][i]))
                for i, (s, e) in enumerate(zip(starts, ends))]
        return dets, [str(n) for n in meta["errors"]]

    def save(self, recording: str, camera: str, key: str, dets: list[BoardDetection], errors: list[str]) -> None:
        sizes = {tuple(d.size) for d in dets}
        if len(sizes) > 1:   # views of one video have one size; anything else is not cached
            return
        size = sizes.pop() if sizes else (0, 0)
        self.store.save(f"{recording}-{camera}", key, {
            "ids": np.concatenate([d.ids for d in dets]) if dets else np.zeros(0, np.int32),
            "image_points": np.concatenate([d.image_points for d in dets]) if dets else np.zeros((0, 2)),
            "object_points": np.concatenate([d.object_points for d in dets]) if dets else np.zeros((0, 3)),
            "counts": np.array([d.n for d in dets], dtype=np.int64),
            "markers": np.array([d.markers for d in dets], dtype=np.int64),
            "views": np.array([d.view for d in dets], dtype=str),
            "notes": np.array([d.note for d in dets], dtype=str),
        }, {"size": [int(v) for v in size], "extras": [d.extra for d in dets], "errors": list(errors)})
