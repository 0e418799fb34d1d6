"""Errors of strobe synchronisation, each naming the recording and camera at fault and what to do."""

from __future__ import annotations

__all__ = ["SyncError", "SyncInputError", "SyncNotFoundError", "SyncStoreError"]


class SyncError(ValueError):
    """Base class of synchronisation errors."""


class SyncInputError(SyncError):
    """Footage or rig log that cannot be synchronised (missing, corrupt, no strobe, …)."""


class SyncNotFoundError(SyncError, FileNotFoundError):
    """The session has no stored synchronisation (or not of the recording or camera asked)."""


class SyncStoreError(SyncError):
    """A stored synchronisation file is damaged or not what it should be."""
