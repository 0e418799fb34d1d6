"""The studio's context, Qt-free: the open session, recent sessions, new sessions, the take list.

:class:`StudioModel` is what every panel of the main window shares: the session that is open
(``session_opened``), its manifest's changes (``session_changed``, after a take was recorded or a
step stored an artifact), the recent sessions, and the shoot-day rules — a new session's rig from
the rig configuration, take names that count up (``take-001``, ``take-002``, …, continuing after
the session's last), and a recorded take written into the session through the one session writer
(:mod:`studio.session.writer`) with its start and stop times from the rig log's take records.

Signals (psygnal) fire on the thread that called the method (the GUI thread for the window).
"""

from __future__ import annotations

import re
import time
from pathlib import Path

from psygnal import Signal

from studio.session import Camera, Light, Manifest, Rig, Session, Take
from studio.rig.riglog import DEFAULT_NAME as RIG_LOG_NAME

__all__ = ["StudioModel", "rig_from_config", "next_take_name", "MAX_RECENT"]

MAX_RECENT = 8
_TAKE = re.compile(r"^(?P<stem>.*?)(?P<num>\d+)$")


def rig_from_config(config, resolution: tuple[int, int] = (1920, 1080), frame_rate: float = 29.97) -> Rig:
    """A session's rig from the rig configuration (:class:`studio.rig.config.RigConfig`): one
    camera per trigger (id ``cam<n>``, the studio's default filter on the filtered ones), one light
    per LED panel (CIE LED-B3: the panels' white LEDs)."""
    from studio.core.library import DEFAULT_FILTER

    cams = [Camera(f"cam{c.number}", c.number, c.pair, c.side, DEFAULT_FILTER if c.filtered else None,
                   "camcorder", tuple(resolution), frame_rate, "bt709") for c in config.cameras]
    lights = [Light(p.number, p.name, "LED-B3") for p in config.panels]
    preset = config.presets[config.default_preset]
    return Rig(config.name, frame_rate, cams, lights,
               {"freq_hz": preset.freq_hz, "width_us": preset.width_us, "phase_us": preset.phase_us})


def next_take_name(existing: list[str], stem: str = "take-") -> str:
    """The next take name after the highest numbered one (``take-007`` → ``take-008``; keeps the
    stem and zero padding of the last numbered take); ``take-001`` for the first."""
    best = None
    for name in existing:
        m = _TAKE.match(name)
        if m and (best is None or int(m["num"]) >= int(best["num"])):
            best = m
    if best is None:
        return f"{stem}001"
    return f"{best['stem']}{int(best['num']) + 1:0{len(best['num'])}d}"


class StudioModel:
    """The open session and the shoot day's rules (see the module docstring)."""

    session_opened = Signal(object)     # the Session (or None when closed)
    session_changed = Signal(object)    # the Session, after its manifest changed
    recent_changed = Signal(list)

    def __init__(self, recent: list[str] | None = None):
        self.session: Session | None = None
        self.recent: list[str] = [str(p) for p in (recent or [])][:MAX_RECENT]

    # -- sessions ----------------------------------------------------------------------------
    @staticmethod
    def load(path: str | Path) -> Session:
        """Read and validate a session (or the ``session`` inside a ``studio synth`` folder); any
        thread (the window does it in the engine). Raises :class:`studio.session.SessionError`."""
        return Session.open(Session.locate(path), check_files=False)

    def set_session(self, session: Session) -> Session:
        """Make a loaded session the open one (``session_opened``)."""
        self.session = session
        self._remember(session.root)
        self.session_opened.emit(session)
        return session

    def open(self, path: str | Path) -> Session:
        """Open and validate a session (raises :class:`studio.session.SessionError`)."""
        return self.set_session(self.load(path))

    def new(self, folder: str | Path, name: str, config) -> Session:
        """Create an empty session for a shoot with this rig, and open it."""
        manifest = Manifest(name, rig_from_config(config), rig_log=None, source={"kind": "capture"},
                            created=time.strftime("%Y-%m-%dT%H:%M:%S%z"))
        return self.load(Session.create(folder, manifest).root)

    def close(self) -> None:
        self.session = None
        self.session_opened.emit(None)

    def _remember(self, root: Path) -> None:
        path = str(Path(root).resolve())
        self.recent = [path] + [p for p in self.recent if p != path][:MAX_RECENT - 1]
        self.recent_changed.emit(list(self.recent))

    def reload(self) -> None:
        """Re-read the open session's manifest (another process or panel changed it)."""
        if self.session is not None:
            self.session.reload()
            self.session_changed.emit(self.session)

    # -- takes -------------------------------------------------------------------------------
    def rig_log_path(self) -> Path | None:
        """Where the rig log of the open session is (its manifest's, or the default name)."""
        if self.session is None:
            return None
        return self.session.path(self.session.manifest.rig_log or RIG_LOG_NAME)

    def next_take_name(self) -> str:
        names = [t.name for t in self.session.manifest.takes] if self.session else []
        return next_take_name(names)

    def take_recorded(self, start, stop=None) -> Take | None:
        """:meth:`write_take`, then ``session_changed`` (on this thread)."""
        take = self.write_take(start, stop)
        if take is not None:
            self.session_changed.emit(self.session)
        return take

    def write_take(self, start, stop=None) -> Take | None:
        """Write a take into the open session: ``start`` and ``stop`` are the rig log's take records
        (dicts with ``t``, ``name``, ``expression``); ``stop`` None records a take still running.
        File I/O (the session writer's lock, a read, an atomic write): any thread but a GUI's.
        Returns the take (None without an open session)."""
        if self.session is None:
            return None
        name = start.get("name") or self.next_take_name()
        take = Take(name, start.get("expression", ""), {}, float(start["t"]),
                    float(stop["t"]) if stop else None)

        def put(m: Manifest) -> None:
            if m.rig_log is None:
                m.rig_log = RIG_LOG_NAME
            previous = next((t for t in m.takes if t.name == name), None)
            if previous is not None:
                take.videos = previous.videos   # footage imported meanwhile stays
            m.takes = [t for t in m.takes if t.name != name] + [take]

        self.session.update(put)
        return take
