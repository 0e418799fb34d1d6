"""Where a session's strobe synchronisation lives, and how it is read and written.

Layout inside the session folder (written atomically: temp file + fsync + rename, so a killed
process leaves the previous file intact), one file per recording, recorded as manifest artifacts
(``sync-<recording>``, kind ``strobe-sync``) like the radiometric calibrations:

    sync/<recording>.json                     the recording's RecordingSync (studio.sync.result)
    sync/profiles/<recording>/<camera>.npy    the row levels the fit read: (frames, rows) float32
                                              linear (``np.load(..., allow_pickle=False)``)

Saving one recording never touches another's file. Reading a damaged or foreign file raises
:class:`SyncStoreError` naming the file. Manifest writes go through :func:`record_artifacts` only
(one place to switch to the session's serialised writer).
"""

from __future__ import annotations

import hashlib
import json
import re
from pathlib import Path

import numpy as np

from studio.session.atomic import atomic_path, write_json_atomic
from studio.session.manifest import Artifact
from studio.session.session import Session
from studio.sync.errors import SyncNotFoundError, SyncStoreError
from studio.sync.result import RecordingSync, SessionSync

__all__ = ["FOLDER", "KIND", "sync_path", "profile_path", "save_recording_sync", "load_sync",
           "load_recording_sync", "load_profile", "record_artifacts"]

FOLDER = "sync"
KIND = "strobe-sync"


def _session(session: Session | str | Path) -> Session:
    return session if isinstance(session, Session) else Session.open(session, check_files=False)


def safe_name(recording: str) -> str:
    """A file name for a recording: itself when it is plain, else a cleaned form with a short hash
    (two names never share a file)."""
    if re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9._-]{0,100}", recording):
        return recording
    clean = re.sub(r"[^A-Za-z0-9._-]+", "_", recording).strip("._")[:60] or "recording"
    return f"{clean}-{hashlib.sha1(recording.encode('utf-8')).hexdigest()[:8]}"


def sync_path(recording: str) -> str:
    """Session-relative path of a recording's synchronisation file."""
    return f"{FOLDER}/{safe_name(recording)}.json"


def profile_path(recording: str, camera: str) -> str:
    return f"{FOLDER}/profiles/{safe_name(recording)}/{safe_name(camera)}.npy"


def record_artifacts(session: Session, artifacts: list[Artifact]) -> None:
    """Record artifacts in the manifest (the one place this package writes the manifest)."""
    for a in artifacts:
        session.add_artifact(a)


def save_recording_sync(session: Session | str | Path, rs: RecordingSync,
                        profiles: dict[str, np.ndarray] | None = None) -> Path:
    """Write a recording's synchronisation (and the row levels it read) and record the artifact."""
    s = _session(session)
    for cam, rows in (profiles or {}).items():
        rel = profile_path(rs.recording, cam)
        with atomic_path(s.path(rel)) as tmp:
            with open(tmp, "wb") as fh:
                np.save(fh, np.ascontiguousarray(rows, dtype=np.float32), allow_pickle=False)
        if cam in rs.cameras:
            rs.cameras[cam].profile = rel
    rel = sync_path(rs.recording)
    path = write_json_atomic(s.path(rel), rs.to_dict())
    synced = sum(c.synced for c in rs.cameras.values())
    record_artifacts(s, [Artifact(f"sync-{rs.recording}", KIND, rel, step="sync",
                                  params={"recording": rs.recording, "cameras": len(rs.cameras),
                                          "synced": synced,
                                          "warnings": sum(len(c.warnings) for c in rs.cameras.values())})])
    return path


def _read(path: Path) -> RecordingSync:
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise SyncStoreError(f"{path}: the synchronisation file is missing; re-run: studio sync") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise SyncStoreError(f"{path}: unreadable ({e}); re-run studio sync for this recording") from None
    try:
        return RecordingSync.from_dict(data)
    except ValueError as e:
        raise SyncStoreError(f"{path}: {e}") from None


def load_recording_sync(session: Session | str | Path, recording: str) -> RecordingSync:
    """The stored synchronisation of one recording (:class:`SyncNotFoundError` if none)."""
    s = _session(session)
    path = s.path(sync_path(recording))
    if not path.exists():
        raise SyncNotFoundError(f"recording {recording!r} is not synchronised yet; run: studio sync {s.root} "
                                f"--recording {recording}")
    rs = _read(path)
    if rs.recording != recording:
        raise SyncStoreError(f"{path} holds recording {rs.recording!r}, expected {recording!r}")
    return rs


def load_sync(session: Session | str | Path) -> SessionSync:
    """Every stored recording synchronisation of the session, in manifest order.

    Raises :class:`SyncNotFoundError` when there is none (naming the command that makes it) and
    :class:`SyncStoreError` naming a damaged file.
    """
    s = _session(session)
    out = {}
    for a in s.manifest.artifacts:
        if a.kind != KIND:
            continue
        rs = _read(s.path(a.path))
        out[rs.recording] = rs
    if not out:
        raise SyncNotFoundError(f"the session {s.root} has no strobe synchronisation yet; run: studio sync {s.root}")
    return SessionSync(out)


def load_profile(session: Session | str | Path, rel: str) -> np.ndarray:
    """The stored row levels (frames, rows) float32 of a camera's recording."""
    s = _session(session)
    path = s.path(rel)
    try:
        a = np.load(path, allow_pickle=False)
    except (OSError, ValueError) as e:
        raise SyncStoreError(f"{path}: unreadable row levels ({e}); re-run studio sync") from None
    if a.ndim != 2:
        raise SyncStoreError(f"{path}: row levels must be (frames, rows), got {a.shape}")
    return a
