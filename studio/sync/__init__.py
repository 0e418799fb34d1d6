"""Strobe synchronisation (issue 9 §1): every camera's frames on the rig controller's clock, and
one virtual global-shutter frame per flash.

    from studio.sync import FlashReader, load_sync, sync_session
    run = sync_session(None, session)            # fit and store (the engine step of `studio sync`)
    sync = load_sync(session)                    # the stored per-recording, per-camera fits
    reader = FlashReader(session)
    frame = reader.image("anger", reader.flashes("anger")[0], "cam1")   # .linear .weight .time_s

Modules: ``events`` (the rig log's marks and flashes per recording), ``tone`` (the curve frames
are linearised through), ``profiles`` (per-row linear levels of a video), ``ramp`` (the split
flash's ramp and its sub-row fit), ``edges`` (lit/dark edges of a video), ``fit`` (association
with the rig log and the clock regression), ``clock`` (the fitted clock), ``checks`` (flags),
``result``/``store`` (the stored artifact), ``pipeline`` (the engine step), ``reader``
(:class:`FlashReader`), ``review`` (the Qt-free model of the sync review). See docs/sync.md.
"""

from studio.sync.errors import SyncError, SyncInputError, SyncNotFoundError, SyncStoreError
from studio.sync.pipeline import SyncRun, sync_session
from studio.sync.reader import FlashFrame, FlashReader
from studio.sync.result import CameraSync, RecordingSync, SessionSync
from studio.sync.store import load_recording_sync, load_sync

__all__ = ["FlashReader", "FlashFrame", "load_sync", "load_recording_sync", "sync_session", "SyncRun",
           "SessionSync", "RecordingSync", "CameraSync", "SyncError", "SyncInputError",
           "SyncNotFoundError", "SyncStoreError"]
