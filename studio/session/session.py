"""A capture session folder: its validated manifest, its files, readers for its videos.

>>> s = Session.open("shoot-2024-05-01")          # validates (SessionError lists problems)
>>> with s.video("anger", "cam1") as v:            # a VideoReader (nominal tone curve)
...     first = v.read(0, "linear")
>>> s.add_artifact(Artifact("textures", "texture-sequence", "derived/textures", step="texturing"))

Every path is resolved inside the folder (:func:`~studio.session.paths.resolve_inside`). Every
manifest change goes through the one writer, :mod:`studio.session.writer` (lock, re-read, merge,
atomic write), so writers in other threads and processes never lose each other's updates.
"""

from __future__ import annotations

import datetime as _dt
from pathlib import Path

from studio.session.manifest import (MANIFEST_NAME, Artifact, Manifest, SessionError, Take, load_manifest,
                                     manifest_path, save_manifest)
from studio.session import writer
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
        self._disk = writer.read_digest(self.root)   # the manifest's bytes when last read/written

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
        with writer.session_lock(folder):
            if manifest_path(folder).exists() and not overwrite:
                raise FileExistsError(f"{folder} already holds a session ({MANIFEST_NAME})")
            save_manifest(folder, manifest)
        return cls(manifest, folder)

    @classmethod
    def locate(cls, path: str | Path) -> Path:
        """The session folder meant by ``path``: the folder itself, its ``session.json``, or the
        ``session`` folder inside what ``studio synth --out`` made. Raises :class:`SessionError`
        (with a "did you mean" when a session lies one level down) otherwise."""
        p = Path(path)
        if manifest_path(p).is_file():
            return manifest_path(p).parent
        if p.is_dir():
            inside = sorted(q.parent for q in p.glob(f"*/{MANIFEST_NAME}"))
            if len(inside) == 1 and inside[0].name == "session":
                return inside[0]
            if inside:
                raise SessionError(str(manifest_path(p)), [
                    "no session manifest here (session.json not found); did you mean "
                    + " or ".join(str(q) for q in inside) + "?"])
        return manifest_path(p).parent   # load_manifest names what is missing

    def save(self) -> None:
        """Write this in-memory manifest (validated, atomically, under the session's lock).

        Refuses — :class:`SessionError` — when the manifest on disk changed since this session
        read or wrote it (another process or panel wrote it): overwriting would silently revert
        that change. Use :meth:`update` for changes, which merges with what is on disk."""
        with writer.session_lock(self.root):
            now = writer.read_digest(self.root)
            if now is not None and now != self._disk:
                raise SessionError(str(manifest_path(self.root)), [
                    "the manifest changed on disk since this session was opened (another process or "
                    "panel wrote it); saving would revert that change — re-open the session, or make "
                    "the change with Session.update"])
            save_manifest(self.root, self.manifest)
            self._disk = writer.read_digest(self.root)

    def update(self, change) -> Manifest:
        """Change the manifest through the one writer: ``change(manifest)`` is applied to the
        manifest as it is on disk now (under the lock) and written; this session's ``manifest``
        becomes what was written. Returns it."""
        with writer.session_lock(self.root):
            self.manifest = writer.update(self.root, change)
            self._disk = writer.read_digest(self.root)
        return self.manifest

    def reload(self) -> Manifest:
        """Re-read the manifest from disk (another writer may have changed it)."""
        self.manifest, _ = load_manifest(self.root, check_files=False)
        self._disk = writer.read_digest(self.root)
        return self.manifest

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

        def put(m: Manifest) -> None:
            others = [a for a in m.artifacts if a.name != artifact.name]
            if len(others) != len(m.artifacts) and not replace:
                raise ValueError(f"artifact {artifact.name!r} already recorded")
            m.artifacts = others + [artifact]

        self.update(put)

    def add_take(self, take: Take) -> None:
        """Record a take (a rig-panel recording, say) in the manifest; a take of that name is
        replaced (its stop time arrives after its start)."""
        def put(m: Manifest) -> None:
            m.takes = [t for t in m.takes if t.name != take.name] + [take]

        self.update(put)

    # -- checks ------------------------------------------------------------------------------
    def video_problems(self, camera_id: str, video, *, decode: bool = True) -> dict[str, str]:
        """What is wrong with one of ``camera_id``'s videos (a manifest :class:`Video`) against the
        manifest: ``{"unreadable" | "frames" | "resolution": message}`` (empty when it agrees).
        ``decode`` also decodes its first frame. The one check behind :meth:`verify_videos` and
        the steps that read a camera's footage (the chart measurement refuses another resolution)."""
        problems: dict[str, str] = {}
        res = tuple(self.manifest.rig.camera(camera_id).resolution)
        try:
            with VideoReader(self.path(video.path)) as r:
                if len(r) != video.frames:
                    problems["frames"] = f"{len(r)} frames in the file, {video.frames} in the manifest"
                if r.resolution != res:
                    problems["resolution"] = (f"{video.path} is {r.resolution[0]}×{r.resolution[1]}, camera "
                                              f"{camera_id} records {res[0]}×{res[1]}: is it another "
                                              "camera's video, or was it re-encoded?")
                if decode:
                    r.read(0)
        except (VideoError, OSError) as exc:
            problems["unreadable"] = str(exc)
        return problems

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
                problems += [f"{where}.videos.{cam}: {msg}" for msg in self.video_problems(cam, v).values()]
        return problems

    def verify(self) -> None:
        """Raise :class:`SessionError` if any video disagrees with the manifest."""
        problems = self.verify_videos()
        if problems:
            raise SessionError(str(manifest_path(self.root)), problems)
