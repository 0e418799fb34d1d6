"""Atomic file writes: write a temporary file beside the target, flush it to disk, rename it.

``os.replace`` is atomic on POSIX and Windows when source and target are on one file system,
so a reader (or a crash) only ever sees the old file or the complete new one, never half of it.
A durable write flushes the file before the rename and the folder after it, so after a power cut
the target is the new file or the old one. A failed write removes its temporary file and leaves
the target untouched; a killed process can leave a ``.<name>.tmp-*`` file beside the target
(never read as the target; safe to delete).
"""

from __future__ import annotations

import json
import os
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Iterator

__all__ = ["atomic_path", "write_bytes_atomic", "write_text_atomic", "write_json_atomic"]


@contextmanager
def atomic_path(target: str | Path, suffix: str | None = None, durable: bool = True) -> Iterator[Path]:
    """A temporary path in ``target``'s folder; renamed onto ``target`` if the block succeeds.

    For writers that insist on a file name (video muxers, image libraries). ``suffix`` (default:
    the target's) keeps the extension so libraries that pick the format from it still do.
    ``durable`` flushes the file to disk before the rename (skip it for many small files inside
    a folder that is itself made visible atomically later).
    """
    target = Path(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.tmp-",
                               suffix=target.suffix if suffix is None else suffix, dir=target.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    os.chmod(tmp_path, 0o644)  # mkstemp makes it private; sessions are shared folders
    try:
        yield tmp_path
        if durable:
            with open(tmp_path, "rb+") as fh:
                os.fsync(fh.fileno())
        os.replace(tmp_path, target)
        if durable:
            _sync_folder(target.parent)   # the rename itself survives a power cut
    except BaseException:
        try:
            tmp_path.unlink()
        except FileNotFoundError:
            pass
        raise


def _sync_folder(folder: Path) -> None:
    """fsync a folder's entry list (POSIX: makes a rename in it durable). Where a folder cannot
    be opened for it (Windows), the rename is still atomic, only perhaps not yet on disk."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def write_bytes_atomic(target: str | Path, data: bytes) -> Path:
    """Write ``data`` to ``target`` atomically; returns the target path."""
    with atomic_path(target) as tmp:
        tmp.write_bytes(data)
    return Path(target)


def write_text_atomic(target: str | Path, text: str) -> Path:
    """Write UTF-8 ``text`` to ``target`` atomically."""
    return write_bytes_atomic(target, text.encode("utf-8"))


def write_json_atomic(target: str | Path, data: Any, indent: int | None = 1) -> Path:
    """Write ``data`` as JSON (UTF-8, sorted as given) to ``target`` atomically."""
    return write_text_atomic(target, json.dumps(data, indent=indent, ensure_ascii=False) + "\n")
