"""The virtual rig's ground truth as a :class:`~studio.reconstruct.sources.FlashSource`.

:class:`TruthSource` gives the true cameras and either the truth's noise-free global-shutter
reference images (``images="reference"``: only the reference flash and its neighbours exist) or
frames assembled from the session's decoded videos with the true timelines
(``images="decoded"``, :mod:`studio.synth.flash_frames`). For development and benchmarks: it
separates the reconstruction's error from the calibration's and the synchronisation's. The
session path (:class:`~studio.reconstruct.sources.SessionSource`) never imports this module.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from studio.reconstruct.cameras import Camera

__all__ = ["TruthSource", "camera_from_virtual"]


def camera_from_virtual(cam) -> Camera:
    """A reconstruction :class:`Camera` of a :class:`studio.synth.cameras.VirtualCamera`."""
    return Camera(cam.id, np.asarray(cam.K, float), np.asarray(cam.dist, float), np.asarray(cam.R, float),
                  np.asarray(cam.t, float), (int(cam.width), int(cam.height)), int(cam.pair), cam.side,
                  cam.filter_name is not None)


class TruthSource:
    """A synthetic session read through its ground truth (see the module docstring).

    ``root`` is the ``studio synth --out`` folder (``session/`` and ``truth/``).
    """

    def __init__(self, root: str | Path, images: str = "decoded"):
        from studio.session import Session
        from studio.synth.flash_frames import TruthFlashReader
        from studio.synth.truth import GroundTruth

        if images not in ("decoded", "reference"):
            raise ValueError(f"images must be 'decoded' or 'reference', got {images!r}")
        self.root = Path(root)
        self.truth = GroundTruth(self.root / "truth")
        self.session = Session.open(self.root / "session", check_files=False)
        self.images = images
        self._reader = TruthFlashReader(self.session, self.truth) if images == "decoded" else None
        self._drop: set[str] = set()

    def without(self, *camera_ids: str) -> "TruthSource":
        """The same source with some cameras' geometry withheld (tests of a missing calibration)."""
        self._drop.update(camera_ids)
        return self

    def cameras(self) -> tuple[dict[str, Camera], list[str]]:
        cams = {cid: camera_from_virtual(c) for cid, c in self.truth.cameras.items() if cid not in self._drop}
        return cams, [f"{cid}: no geometric calibration" for cid in sorted(self._drop)]

    def flashes(self, take: str) -> list[int]:
        if self.images == "reference":
            ref = self.truth.reference_flash(take)
            out = [ref]
            for which, f in (("prev", ref - 1), ("next", ref + 1)):
                if (self.truth.root / "takes" / take / "reference" / f"{next(iter(self.truth.cameras))}-{which}.exr").exists():
                    out.append(f)
            return sorted(out)
        return self._reader.flashes(take)

    def image(self, take: str, flash: int, camera_id: str) -> np.ndarray:
        if self.images == "decoded":
            return self._reader.image(take, flash, camera_id).linear
        ref = self.truth.reference_flash(take)
        which = {ref: "", ref - 1: "prev", ref + 1: "next"}.get(flash)
        if which is None:
            raise KeyError(f"{take}: the truth holds reference images of flashes {ref - 1}–{ref + 1} only")
        r = self.truth.reference(take, camera_id, which)
        return np.stack([r["R"], r["G"], r["B"]], axis=-1).astype(np.float32)

    def close(self) -> None:
        if self._reader is not None:
            self._reader.close()
