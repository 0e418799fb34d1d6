"""The one writer of a session's manifest: serialised across threads and processes.

Every change to ``session.json`` goes through :func:`update`: under the session's lock it re-reads
the manifest from disk, applies the change to what it read (not to a copy held in memory since the
session was opened), validates and writes it atomically. So two writers never lose each other's
update — two ``studio calibrate radiometric`` runs on cameras 1–4 and 5–8 end with all eight
artifacts, a re-solve and a review saved at once on two engine workers both land — and an edit made
to the manifest while a run goes on is kept, not reverted by the run's next write.

The lock is ``flock(2)`` on ``<session>/.session.lock`` (it works between processes on one machine,
and on NFSv4 and most cluster file systems), taken inside a per-folder thread lock, re-entrant on
its thread. Holding it takes milliseconds (one read and one write of the manifest); a writer that
finds it taken waits up to ``timeout`` seconds, then raises :class:`SessionBusy`, which names the
process that holds it (pid, command, since when). The lock file is emptied when released, so a
session's files stay byte-identical from run to run.
"""

from __future__ import annotations

import json
import os
import sys
import threading
import time
from contextlib import contextmanager
from pathlib import Path
from typing import Callable, Iterator

from studio.session.manifest import Manifest, SessionError, load_manifest, manifest_path, save_manifest

try:
    import fcntl
except ImportError:  # pragma: no cover — Windows: only the thread lock (one process per session)
    fcntl = None

__all__ = ["SessionBusy", "LOCK_NAME", "session_lock", "update", "read_digest"]

LOCK_NAME = ".session.lock"
DEFAULT_TIMEOUT = 30.0

_registry_lock = threading.Lock()
_thread_locks: dict[str, threading.RLock] = {}
_held = threading.local()   # folder → depth of this thread's holds


class SessionBusy(SessionError):
    """Another process (or thread) kept the session's lock for longer than the timeout."""

    def __init__(self, folder: str | Path, owner: str, waited: float):
        self.owner = owner
        self.waited = waited
        super().__init__(str(folder), [f"the session is busy: its manifest is being written by {owner}; "
                                       f"waited {waited:.1f} s — try again when that process is done"])


def _folder_key(folder: str | Path) -> str:
    return str(Path(folder).resolve())


def _thread_lock(key: str) -> threading.RLock:
    with _registry_lock:
        return _thread_locks.setdefault(key, threading.RLock())


def _owner_text(fh) -> str:
    try:
        fh.seek(0)
        info = json.loads(fh.read() or "{}")
    except (OSError, ValueError):
        info = {}
    if not info:
        return "another process"
    since = time.strftime("%H:%M:%S", time.localtime(info.get("since", 0)))
    return f"pid {info.get('pid')} ({info.get('command', '?')}) since {since}"


@contextmanager
def session_lock(folder: str | Path, timeout: float = DEFAULT_TIMEOUT) -> Iterator[None]:
    """Hold the session's write lock (threads and processes); re-entrant on one thread.

    Waits up to ``timeout`` s (polling every 20 ms), then raises :class:`SessionBusy`."""
    key = _folder_key(folder)
    depth = getattr(_held, "depth", None)
    if depth is None:
        depth = _held.depth = {}
    if depth.get(key):
        depth[key] += 1
        try:
            yield
        finally:
            depth[key] -= 1
        return
    t0 = time.monotonic()
    tlock = _thread_lock(key)
    if not tlock.acquire(timeout=timeout):
        raise SessionBusy(folder, "another thread of this process", time.monotonic() - t0)
    fh = None
    try:
        if fcntl is not None:
            fh = open(Path(key) / LOCK_NAME, "a+", encoding="utf-8")
            while True:
                try:
                    fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
                    break
                except BlockingIOError:
                    waited = time.monotonic() - t0
                    if waited >= timeout:
                        raise SessionBusy(folder, _owner_text(fh), waited) from None
                    time.sleep(0.02)
            fh.seek(0)
            fh.truncate()
            fh.write(json.dumps({"pid": os.getpid(), "command": " ".join(Path(a).name if i == 0 else a
                                                                          for i, a in enumerate(sys.argv[:4])),
                                 "since": time.time()}))
            fh.flush()
        depth[key] = 1
        try:
            yield
        finally:
            depth[key] = 0
    finally:
        if fh is not None:
            try:
                fh.seek(0)
                fh.truncate()
                fh.flush()
                fcntl.flock(fh.fileno(), fcntl.LOCK_UN)
            finally:
                fh.close()
        tlock.release()


def read_digest(folder: str | Path) -> bytes | None:
    """The manifest file's bytes as they are on disk now (None if there is none): what
    :meth:`studio.session.Session.save` compares to detect a change made by another writer."""
    try:
        return manifest_path(folder).read_bytes()
    except FileNotFoundError:
        return None


def update(folder: str | Path, change: Callable[[Manifest], Manifest | None], *,
           timeout: float = DEFAULT_TIMEOUT) -> Manifest:
    """Apply ``change`` to the manifest as it is on disk, under the lock, and write it.

    ``change(manifest)`` edits the manifest in place (or returns a new one); if it raises, nothing
    is written. Returns the manifest written. Raises :class:`SessionBusy` after ``timeout`` s of
    waiting, :class:`SessionError` if the manifest on disk (or the changed one) is invalid."""
    with session_lock(folder, timeout):
        manifest, root = load_manifest(folder, check_files=False)
        changed = change(manifest)
        if changed is not None:
            manifest = changed
        save_manifest(root, manifest)
        return manifest
