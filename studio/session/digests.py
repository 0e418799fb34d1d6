"""Content digests of a session's files, cached so an unchanged session is hashed in milliseconds.

A step's key (:mod:`studio.app.pipeline`) and a cached chart or board measurement
(:mod:`studio.calibration.cache`) are built from the digests of the files they read. Hashing
a take's videos (hundreds of MB) at every ``studio run`` / ``studio status`` would take seconds,
so each digest is cached in ``pipeline/digests.json`` with the file's size and modification time
(ns) and reused while both match — the rule ``make``, ``rsync`` and git's index use. A file
changed in place within the same nanosecond with the same size would be missed; nothing in a
capture session is written that way.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

from studio.session.atomic import write_json_atomic

__all__ = ["CACHE", "DigestCache", "sha256_file"]

CACHE = "pipeline/digests.json"
_CHUNK = 1 << 20


def sha256_file(path: Path) -> str:
    """Hex SHA-256 of a file's bytes, read in 1 MiB chunks."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        while chunk := fh.read(_CHUNK):
            h.update(chunk)
    return h.hexdigest()


class DigestCache:
    """Digests of files under ``root`` (session-relative paths), cached on disk by size and mtime."""

    def __init__(self, root: str | Path):
        self.root = Path(root)
        self._path = self.root / CACHE
        try:
            data = json.loads(self._path.read_text(encoding="utf-8"))
            self._entries: dict[str, list] = data if isinstance(data, dict) else {}
        except (OSError, ValueError):   # none yet, or damaged: rebuilt (it is only a cache)
            self._entries = {}
        self._dirty = False

    def digest(self, rel: str) -> str:
        """The file's digest, or ``"missing"`` when it does not exist."""
        path = self.root / rel
        try:
            st = path.stat()
        except FileNotFoundError:
            return "missing"
        entry = self._entries.get(rel)
        if isinstance(entry, list) and len(entry) == 3 and entry[:2] == [st.st_size, st.st_mtime_ns]:
            return str(entry[2])
        value = sha256_file(path)
        self._entries[rel] = [st.st_size, st.st_mtime_ns, value]
        self._dirty = True
        return value

    def save(self) -> None:
        """Write the cache back if it learned anything (atomically; a lost cache costs a re-hash)."""
        if self._dirty:
            write_json_atomic(self._path, self._entries, indent=None)
            self._dirty = False
