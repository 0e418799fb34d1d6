"""A capture session folder: its validated manifest, its files, readers for its videos.

>>> s = Session.open("shoot-2024-05-01")          # validates (SessionError lists problems)
>>> with s.video("anger", "cam1") as v:            # a VideoReader (nominal tone curve)
...     first = v.read(0, "linear")
>>> s.add_artifact(Artifact("textures", "texture-sequence", "derived/textures", step="texturing"))

Every path is resolved inside the folder (:func:`~studio.session.paths.resolve_inside`); the
manifest is rewritten atomically on every change.
"""

from __future__ import annotations

import datetime as _dt
from pathlib import Path

from studio.session.manifest import (MANIFEST_NAME, Artifact, Manifest, SessionError, load_manifest,
                                     manifest_path, save_manifest)
from studio.session.paths import resolve_inside
from studio.session.riglog import read_records, take_windows
from studio.core.transfer import ToneCurve, tone_curve
from studio.session.video import VideoError, VideoReader

__all__ = ["Session"]


class Session:
    """An open session: ``manifest`` (a :class:`Manifest`) and ``root`` (its folder)."""

    def __init__(self, manifest: Manifest, root: str | Path):
        self.manifest = manifest
        self.root = Path(root)

    # -- opening and saving ------------------------------------------------------------------
    @classmethod
    def open(cls, path: str | Path, *, check_files: bool = True) -> "Session":
        """Open and validate a session folder (or its ``session.json``)."""
        manifest, root = load_manifest(path, check_files=check_files)
        return cls(manifest, root)

    @classmethod
    def create(cls, folder: str | Path, manifest: Manifest, *, overwrite: bool = False) -> "Session":
        """Write ``manifest`` into ``folder`` (made if needed); refuses to replace a session."""
        folder = Path(folder)
        if manifest_path(folder).exists() and not overwrite:
            raise FileExistsError(f"{folder} already holds a session ({MANIFEST_NAME}); "
                                  "choose another folder or allow overwriting")
        folder.mkdir(parents=True, exist_ok=True)
        save_manifest(folder, manifest)
        return cls(manifest, folder)

    def save(self) -> None:
        """Rewrite the manifest (validated, atomically)."""
        save_manifest(self.root, self.manifest)

    # -- files -------------------------------------------------------------------------------
    def path(self, rel: str) -> Path:
        """Absolute path of a manifest path (refuses paths escaping the folder)."""
        return resolve_inside(self.root, rel)

    def tone_curve(self, camera_id: str) -> ToneCurve:
        """The camera's nominal tone curve (a calibrated one comes from a calibration artifact)."""
        return tone_curve(self.manifest.rig.camera(camera_id).tone_curve)

    def video(self, take: str, camera_id: str, tone: ToneCurve | str | None = None) -> VideoReader:
        """Reader of one take's video from one camera."""
        t = self.manifest.take(take)
        if camera_id not in t.videos:
            raise KeyError(f"take {take!r} has no video from camera {camera_id!r} "
                           f"(it has: {sorted(t.videos)})")
        return VideoReader(self.path(t.videos[camera_id].path), tone or self.tone_curve(camera_id))

    def rig_log(self) -> list[dict]:
        """The rig log's records (empty when the session has none)."""
        if self.manifest.rig_log is None:
            return []
        return read_records(self.path(self.manifest.rig_log))

    def take_windows(self) -> dict[str, tuple[float, float | None]]:
        """Take name → (start, stop) host times from the rig log's take records."""
        return take_windows(self.rig_log())

    def add_artifact(self, artifact: Artifact, *, replace: bool = True) -> None:
        """Record a derived artifact (its file must exist) and save the manifest."""
        if not self.path(artifact.path).exists():
            raise FileNotFoundError(f"artifact {artifact.name!r}: {artifact.path!r} does not exist "
                                    "in the session; write it before recording it")
        if not artifact.created:
            artifact.created = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
        others = [a for a in self.manifest.artifacts if a.name != artifact.name]
        if len(others) != len(self.manifest.artifacts) and not replace:
            raise ValueError(f"artifact {artifact.name!r} already recorded")
        self.manifest.artifacts = others + [artifact]
        self.save()

    # -- checks ------------------------------------------------------------------------------
    def verify_videos(self) -> list[str]:
        """Open every video and compare it with the manifest (frame count, resolution).

        Returns the problems found (empty if all agree); decodes the first frame of each.
        """
        problems = []
        m = self.manifest
        groups = [(f"takes[{i}]", t.videos) for i, t in enumerate(m.takes)]
        groups += [(f"calibration.charts[{i}]", c.videos) for i, c in enumerate(m.calibration.charts)]
        groups += [(f"calibration.boards[{i}]", b.videos) for i, b in enumerate(m.calibration.boards)]
        for where, videos in groups:
            for cam, v in videos.items():
                w = f"{where}.videos.{cam}"
                res = m.rig.camera(cam).resolution
                try:
                    with VideoReader(self.path(v.path)) as r:
                        if len(r) != v.frames:
                            problems.append(f"{w}: {len(r)} frames in the file, {v.frames} in the manifest")
                        if r.resolution != tuple(res):
                            problems.append(f"{w}: {r.resolution[0]}×{r.resolution[1]} in the file, "
                                            f"{res[0]}×{res[1]} for camera {cam}")
                        r.read(0)
                except (VideoError, OSError) as exc:
                    problems.append(f"{w}: {exc}")
        return problems

    def verify(self) -> None:
        """Raise :class:`SessionError` if any video disagrees with the manifest."""
        problems = self.verify_videos()
        if problems:
            raise SessionError(str(manifest_path(self.root)), problems)
