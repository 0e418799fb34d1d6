"""Where reconstruction gets its cameras and its flash images: the one adapter.

The pipeline asks a :class:`FlashSource` for the calibrated cameras, the flashes of a take and
the linear global-shutter image of a flash seen by a camera — nothing else. Two sources exist:

* :class:`studio.reconstruct.truth_source.TruthSource` — the virtual rig's ground truth (true
  cameras, reference or truth-timed frames): development and benchmarks only. It lives in its own
  module so that nothing on the session path imports the virtual rig (an import contract).
* :class:`SessionSource` — the real pipeline's: the session's own geometric calibration
  (:func:`studio.calibration.geometric.load_rig_geometry`, converted in
  :func:`camera_from_geometry`, the one place a stored calibration becomes a reconstruction
  :class:`Camera`) and its strobe synchronisation (:class:`studio.sync.FlashReader`: frames
  assembled from the decoded videos, linearised through each camera's tone curve). It never reads
  the virtual rig: a virtual session reconstructs through it exactly as a real one does.

A camera whose frame cannot be read (not synchronised for that take, a damaged video) raises
:class:`SourceError`; the pipeline names it and skips that camera's pair, the rest goes on.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from studio.reconstruct.cameras import Camera

__all__ = ["FlashSource", "SessionSource", "SourceError", "camera_from_geometry"]


class SourceError(RuntimeError):
    """A frame the source cannot give (names the take, flash, camera and what to run)."""


class FlashSource(Protocol):
    """What reconstruction reads (see the module docstring)."""

    def cameras(self) -> tuple[dict[str, Camera], list[str]]:
        """The cameras with a geometric calibration, and a message per camera without one."""

    def flashes(self, take: str) -> list[int]:
        """The flashes of a take that every camera recorded whole."""

    def image(self, take: str, flash: int, camera_id: str) -> np.ndarray:
        """(H, W, 3) float32 camera-linear RGB of the global-shutter image of a flash."""


def camera_from_geometry(geo, cam) -> Camera:
    """A reconstruction :class:`Camera` of a stored calibration.

    ``geo`` is a :class:`studio.calibration.geometric.CameraGeometry` (K, dist, R, t in mm rig →
    camera, size); ``cam`` the session manifest's camera (:class:`studio.session.manifest.Camera`:
    pair, side, filter). Both follow the same conventions (docs/interfaces: rig mm, OpenCV axes),
    so the conversion is a copy (the calibration's σ and the pair's board-triangulation RMS too:
    the cross-check's threshold allows for them); a calibration made for another image size than the camera records is refused, naming
    the camera.
    """
    size = (int(geo.size[0]), int(geo.size[1]))
    if any(cam.resolution) and tuple(int(x) for x in cam.resolution) != size:
        raise ValueError(f"camera {cam.id}: its geometric calibration holds for {size[0]}×{size[1]} images but the "
                         f"camera records {cam.resolution[0]}×{cam.resolution[1]}; re-run the geometric calibration")
    from studio.reconstruct.tolerance import PAIR_RMS_KEY

    sigma = {k: float(v) for k, v in geo.sigma.items() if v is not None and np.isfinite(v)}
    pair_rms = geo.residuals.get("pair_triangulation_rms_mm")
    if pair_rms is not None and np.isfinite(pair_rms):
        sigma[PAIR_RMS_KEY] = float(pair_rms)
    return Camera(cam.id, geo.K.copy(), geo.dist.copy(), geo.R.copy(), geo.t.copy(), size, int(cam.pair),
                  cam.side, cam.filter is not None, sigma)


class SessionSource:
    """A session read through its own calibration and synchronisation (module docstring).

    ``session`` a :class:`studio.session.Session` or its folder. Raises ``FileNotFoundError``
    saying what to run when the session has no geometric calibration of any camera
    (``studio calibrate geometric``) or no strobe synchronisation (``studio sync``); cameras without
    a calibration are left out and named by :meth:`cameras` (their pair is skipped).
    ``tones`` is passed to the :class:`~studio.sync.FlashReader` (tone curves known otherwise).
    """

    def __init__(self, session, *, tones: dict | None = None):
        from studio.calibration.geometric import load_rig_geometry
        from studio.session import Session
        from studio.sync import FlashReader

        self.session = session if isinstance(session, Session) else Session.open(session, check_files=False)
        root = self.session.root
        self._geometry = load_rig_geometry(self.session, require_all=False)
        rig = self.session.manifest.rig.cameras
        if not self._geometry:
            raise FileNotFoundError(f"the session {root} has no geometric calibration of any camera; "
                                    f"run: studio calibrate geometric {root}")
        self._cams: dict[str, Camera] = {}
        self._problems: list[str] = []
        for c in rig:
            if c.id not in self._geometry:
                self._problems.append(f"{c.id}: no geometric calibration (run: studio calibrate geometric {root})")
                continue
            try:
                self._cams[c.id] = camera_from_geometry(self._geometry[c.id], c)
            except ValueError as exc:
                self._problems.append(str(exc))
        self._reader = FlashReader(self.session, tones=tones)  # SyncNotFoundError names `studio sync`
        self.warnings = self._reader.warnings

    @property
    def geometry(self) -> dict:
        """The stored :class:`~studio.calibration.geometric.CameraGeometry` per camera id."""
        return dict(self._geometry)

    def cameras(self) -> tuple[dict[str, Camera], list[str]]:
        return dict(self._cams), list(self._problems)

    def takes(self) -> list[str]:
        """The session's takes that are synchronised (what :meth:`flashes` can be asked about)."""
        return [t.name for t in self.session.manifest.takes if t.name in self._reader.sync]

    def flashes(self, take: str) -> list[int]:
        if take not in self._reader.sync:
            known = [t.name for t in self.session.manifest.takes]
            if take not in known:
                raise KeyError(f"the session has no take {take!r} (takes: {', '.join(known) or 'none'})")
            raise FileNotFoundError(f"take {take!r} is not synchronised; run: studio sync {self.session.root} "
                                    f"--recording {take}")
        return self._reader.flashes(take)

    def image(self, take: str, flash: int, camera_id: str) -> np.ndarray:
        from studio.sync import SyncError

        try:
            frame = self._reader.image(take, flash, camera_id)
        except (SyncError, KeyError) as exc:
            raise SourceError(f"take {take!r}, flash {flash}, camera {camera_id}: {exc}") from None
        img = frame.linear
        cam = self._cams.get(camera_id)
        if cam is not None and (img.shape[1], img.shape[0]) != cam.size:
            raise SourceError(f"camera {camera_id}: frames are {img.shape[1]}×{img.shape[0]} but its geometric "
                              f"calibration holds for {cam.size[0]}×{cam.size[1]}; re-run the geometric calibration")
        return img

    def close(self) -> None:
        self._reader.close()
