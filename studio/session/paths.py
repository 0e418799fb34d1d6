"""Paths inside a session folder: relative, forward-slashed, and never escaping the folder."""

from __future__ import annotations

from pathlib import Path, PurePosixPath

__all__ = ["SessionPathError", "check_relative", "resolve_inside"]


class SessionPathError(ValueError):
    """A path in a manifest that is not a plain relative path inside the session folder."""


def check_relative(rel: str) -> PurePosixPath:
    """Validate the *form* of a manifest path: relative, POSIX separators, no ``..``, no drive."""
    if not isinstance(rel, str) or not rel.strip():
        raise SessionPathError("must be a non-empty relative path string")
    if "\\" in rel:
        raise SessionPathError(f"{rel!r} uses backslashes; manifest paths use '/'")
    if "\x00" in rel:
        raise SessionPathError(f"{rel!r} contains a NUL byte")
    p = PurePosixPath(rel)
    if p.is_absolute() or (len(rel) > 1 and rel[1] == ":"):
        raise SessionPathError(f"{rel!r} is absolute; paths must be relative to the session folder")
    if any(part == ".." for part in p.parts):
        raise SessionPathError(f"{rel!r} escapes the session folder ('..')")
    return p


def resolve_inside(root: str | Path, rel: str) -> Path:
    """The absolute path of manifest path ``rel`` under ``root``, symlinks resolved.

    Raises :class:`SessionPathError` when ``rel`` is malformed or resolves (through a symlink)
    outside ``root``.
    """
    p = check_relative(rel)
    root_r = Path(root).resolve()
    full = (root_r / Path(*p.parts)).resolve()
    if full != root_r and root_r not in full.parents:
        raise SessionPathError(f"{rel!r} resolves outside the session folder (to {full})")
    return full
