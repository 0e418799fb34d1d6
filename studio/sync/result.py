"""The stored synchronisation of a session: per recording, per camera, the fitted clock, the
flashes the camera recorded and the flags, as plain JSON-safe data.

Units: seconds of rig time (the rig controller's clock, :mod:`studio.sync.events`) unless a name
says otherwise; rows and frames are 0-based file indices.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from studio.sync.clock import FrameClock
from studio.sync.events import RecordingEvents

__all__ = ["SCHEMA", "Drop", "CameraSync", "RecordingSync", "SessionSync", "STATUSES", "plain"]

SCHEMA = {"format": "studio.strobe-sync", "version": 1}

#: a camera's status in a recording: synced; or why not
STATUSES = ("synced", "no-flashes", "no-strobe", "unmatched", "failed")


@dataclass
class Drop:
    """Frames a camera dropped: ``count`` frames missing before file frame ``after`` (the first
    frame known to come after them); ``before`` the last file frame known to come before. When
    ``before == after − 1`` the place is exact; frames in between are of unknown place."""

    after: int
    count: int
    before: int

    @property
    def uncertain(self) -> tuple[int, int] | None:
        """Inclusive range of file frames whose place is unknown (None when located)."""
        return (self.before + 1, self.after - 1) if self.after - 1 >= self.before + 1 else None


@dataclass
class CameraSync:
    """One camera in one recording (module docstring for units).

    ``start_s`` rig time of file frame 0's first row; ``frame_period_s``; ``readout_s`` first →
    last row; ``*_sigma_s`` standard errors; ``flashes`` the strobe flashes (indices) the camera
    recorded whole and saw, ``flashes_s`` their rising edges; ``marks_s`` the sync marks it saw;
    ``pulses`` every pulse's status ({label, time_s, status, frames, lit, split_row});
    ``edges`` every measured edge with the pulse it was matched to and its residual (µs);
    ``flags`` machine-readable problems, ``warnings`` the same for people.
    """

    camera: str
    status: str
    rows: int = 0
    frames: int = 0
    start_s: float | None = None
    frame_period_s: float | None = None
    readout_s: float | None = None
    start_sigma_s: float | None = None
    frame_period_sigma_s: float | None = None
    readout_sigma_s: float | None = None
    step_bias_s: float | None = None
    drops: list[Drop] = field(default_factory=list)
    flashes: list[int] = field(default_factory=list)
    flashes_s: list[float] = field(default_factory=list)
    marks_s: list[float] = field(default_factory=list)
    pulses: list[dict[str, Any]] = field(default_factory=list)
    edges: list[dict[str, Any]] = field(default_factory=list)
    flags: dict[str, Any] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    tone: str = ""
    profile: str | None = None       # session-relative .npy of the row levels (frames, rows)
    classes: str = ""                # per frame: d dark, f fully lit, p partly lit

    @property
    def synced(self) -> bool:
        return self.status == "synced" and self.start_s is not None

    def clock(self) -> FrameClock:
        """The fitted clock (raises ValueError when the camera is not synced)."""
        if not self.synced:
            raise ValueError(f"camera {self.camera} is not synced ({self.status})")
        return FrameClock(float(self.start_s), float(self.frame_period_s), float(self.readout_s), self.rows,
                          self.frames, [(d.after, d.count) for d in self.drops])

    def uncertain_frames(self) -> list[tuple[int, int]]:
        return [d.uncertain for d in self.drops if d.uncertain is not None]

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["drops"] = [asdict(x) for x in self.drops]
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "CameraSync":
        d = dict(d)
        d["drops"] = [Drop(**x) for x in d.get("drops", [])]
        known = cls.__dataclass_fields__
        return cls(**{k: v for k, v in d.items() if k in known})


@dataclass
class RecordingSync:
    """A recording: its rig-log events and every camera's :class:`CameraSync`."""

    recording: str
    events: RecordingEvents
    cameras: dict[str, CameraSync] = field(default_factory=dict)
    created: str = ""
    provenance: dict[str, Any] = field(default_factory=dict)

    def flashes(self) -> list[int]:
        """Strobe flashes every synced camera of the recording recorded and saw (sorted)."""
        synced = [c for c in self.cameras.values() if c.synced]
        if not synced:
            return []
        common = set(synced[0].flashes)
        for c in synced[1:]:
            common &= set(c.flashes)
        return sorted(common)

    def to_dict(self) -> dict[str, Any]:
        return plain({**SCHEMA, "recording": self.recording, "created": self.created, "provenance": self.provenance,
                      "events": self.events.to_dict(), "cameras": {k: v.to_dict() for k, v in self.cameras.items()}})

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "RecordingSync":
        if d.get("format") != SCHEMA["format"]:
            raise ValueError(f"not a strobe synchronisation (format {d.get('format')!r})")
        if d.get("version") != SCHEMA["version"]:
            raise ValueError(f"strobe synchronisation version {d.get('version')!r}; this studio reads "
                             f"version {SCHEMA['version']}")
        try:
            return cls(str(d["recording"]), RecordingEvents.from_dict(d["events"]),
                       {k: CameraSync.from_dict(v) for k, v in d["cameras"].items()},
                       str(d.get("created", "")), dict(d.get("provenance", {})))
        except (KeyError, TypeError) as e:
            raise ValueError(f"strobe synchronisation: missing or bad field ({e})") from None


@dataclass
class SessionSync:
    """Every stored recording's synchronisation: ``recordings`` name → :class:`RecordingSync`."""

    recordings: dict[str, RecordingSync]

    def __getitem__(self, recording: str) -> RecordingSync:
        try:
            return self.recordings[recording]
        except KeyError:
            raise KeyError(f"recording {recording!r} is not synchronised (synchronised: "
                           f"{', '.join(sorted(self.recordings)) or 'none'})") from None

    def __contains__(self, recording: str) -> bool:
        return recording in self.recordings

    def __iter__(self):
        return iter(self.recordings)

    def camera(self, recording: str, camera: str) -> CameraSync:
        rec = self[recording]
        if camera not in rec.cameras:
            raise KeyError(f"camera {camera} has no synchronisation in recording {recording!r} "
                           f"(it has: {', '.join(sorted(rec.cameras))})")
        return rec.cameras[camera]



def plain(x):
    """``x`` with numpy scalars and arrays turned into Python numbers and lists (JSON-safe)."""
    if isinstance(x, dict):
        return {str(k): plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [plain(v) for v in x]
    if isinstance(x, np.ndarray):
        return plain(x.tolist())
    if isinstance(x, np.floating):
        return float(x)
    if isinstance(x, (np.integer, np.bool_)):
        return x.item()
    return x
