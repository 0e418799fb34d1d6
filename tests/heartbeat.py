"""A heartbeat on the GUI thread: every GUI test fails if the studio held the event loop > 50 ms.

A 10 ms QTimer ticks on the GUI thread. Between two ticks it reads the GUI thread's own CPU time
(``time.thread_time``): a gap in which the GUI thread *ran* for more than the limit is a stall —
work done on the GUI thread (a slot, a paint, an import). CPU time, not wall time, because this
machine is shared: a loaded CPU delays ticks without the GUI thread doing anything, and a test
must not fail for that. A monitor thread samples the GUI thread's Python stack while a tick is
late, so a stall names the code that held it, and it catches the other kind of freeze — the GUI
thread *waiting* (a ``Future.result``, an ``Event.wait``, a lock) inside the studio's code, which
uses no CPU but blocks all the same.

Stalls spent in a test's own code (a test computing a reference on the GUI thread) are not the
studio's and are reported apart. Every test's worst stall is kept for the summary
(``scripts/test`` prints "GUI heartbeat" figures at the end).
"""

from __future__ import annotations

import sys
import threading
import time
import traceback
from dataclasses import dataclass, field

LIMIT_S = 0.050
INTERVAL_MS = 10
BLOCKING = {("threading.py", "wait"), ("threading.py", "acquire"), ("threading.py", "join"),
            ("_base.py", "result"), ("_base.py", "wait"), ("queue.py", "get"), ("jobs.py", "wait"),
            ("jobs.py", "result")}


@dataclass
class Stall:
    cpu_s: float
    wall_s: float
    kind: str          # "busy" (the GUI thread ran) or "blocked" (it waited in studio code)
    owner: str         # "studio" or "test"
    where: str         # innermost studio (or test) frame, and the stack


@dataclass
class Report:
    test: str
    stalls: list[Stall] = field(default_factory=list)
    max_cpu_s: float = 0.0
    max_wall_s: float = 0.0
    ticks: int = 0

    def failures(self) -> list[Stall]:
        return [s for s in self.stalls if s.owner == "studio"]


def _classify(frames: list) -> tuple[str, str, bool]:
    """(owner, where, blocked) of a GUI-thread stack (outermost first; frames with ``filename``,
    ``lineno``, ``name``).

    The studio owns a stall when its code runs from the event loop (under pytest-qt's wait) or
    from a test calling a GUI entry point (``studio/gui``: what a click does); a test calling the
    science or the virtual rig directly (a reference it compares with) owns its own stall."""
    owner = "studio"
    tests = [i for i, f in enumerate(frames) if "/tests/" in f.filename]
    if tests:
        t = tests[-1]
        below = frames[t + 1:]
        if not any("pytestqt" in f.filename for f in below):
            first = next((f for f in below if "/studio/" in f.filename), None)
            owner = "studio" if first is not None and "/studio/gui/" in first.filename else "test"
    if not tests and not any("pytestqt" in f.filename for f in frames) and \
            any("/_pytest/" in f.filename for f in frames):
        owner = "test"   # pytest's own work (reporting a failure) on the GUI thread
    last = frames[-1] if frames else None
    blocked = bool(last is not None and (last.filename.rsplit("/", 1)[-1], last.name) in BLOCKING and
                   any("/studio/" in f.filename for f in frames))
    studio = [f for f in frames if "/studio/" in f.filename]
    if blocked:   # name the studio code that waits, not the wait itself
        studio = [f for f in studio if not f.filename.endswith("/engine/jobs.py")] or studio
    pick = studio[-1] if studio else (frames[tests[-1]] if tests else last)
    where = f"{pick.filename.split('/studio/')[-1].split('/tests/')[-1] if pick else '?'}:{pick.lineno if pick else 0} {pick.name if pick else ''}"
    return owner, where, blocked


class Heartbeat:
    def __init__(self, test: str, limit_s: float = LIMIT_S):
        from PySide6.QtCore import QTimer

        self.limit = limit_s
        self.report = Report(test)
        self.gui_ident = threading.get_ident()
        self._wall = time.perf_counter()
        self._cpu = time.thread_time()
        self._samples: list[tuple[str, str, bool]] = []
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self.timer = QTimer()
        self.timer.setInterval(INTERVAL_MS)
        self.timer.timeout.connect(self._tick)
        self.profiler = None
        import stall_profile

        if stall_profile.enabled():   # opt-in: what the GUI thread did in each late tick
            self.profiler = stall_profile.StallProfiler(self.gui_ident, test)

    def start(self) -> "Heartbeat":
        self._wall, self._cpu = time.perf_counter(), time.thread_time()
        self.timer.start()
        self._monitor = threading.Thread(target=self._watch, name="heartbeat-monitor", daemon=True)
        self._monitor.start()
        if self.profiler is not None:
            self.profiler.start()
        return self

    def stop(self) -> Report:
        """Stop measuring (idempotent); the report."""
        if self._stop.is_set():
            return self.report
        self.timer.stop()
        self._tick()
        self._stop.set()
        self._monitor.join(1.0)
        if self.profiler is not None:
            self.profiler.stop()
        return self.report

    def _tick(self) -> None:
        wall, cpu = time.perf_counter(), time.thread_time()
        dw, dc = wall - self._wall, cpu - self._cpu
        if self.profiler is not None:
            self.profiler.gap(self._wall, wall, dc)
        self._wall, self._cpu = wall, cpu
        r = self.report
        r.ticks += 1
        with self._lock:
            samples, self._samples = self._samples, []
        owner_where = [s for s in samples]
        blocked = [s for s in owner_where if s[2] and s[0] == "studio"]
        studio = [s for s in owner_where if s[0] == "studio"]
        # the studio's share of the gap: the share of the stack samples in its code (a gap too
        # short to be sampled is the studio's: nothing says otherwise)
        share = len(studio) / len(owner_where) if owner_where else 1.0
        if dc * share > self.limit or blocked:
            owner = "studio"
        elif dc > self.limit:
            owner = "test"
        if dc > self.limit or blocked:
            pool = blocked or studio or owner_where
            if pool:
                from collections import Counter

                where = ", ".join(f"{w} ×{n}" for w, n in Counter(s[1] for s in pool).most_common(3))
            else:
                where = "(not sampled: Qt or a C extension)"
            r.stalls.append(Stall(dc * share if owner == "studio" else dc, dw,
                                  "blocked" if blocked and dc * share <= self.limit else "busy", owner, where))
        r.max_cpu_s = max(r.max_cpu_s, dc * share)   # the studio's, not a test's own computation
        r.max_wall_s = max(r.max_wall_s, dw)

    def _watch(self) -> None:
        """Sample the GUI thread's stack while a tick is late. Through faulthandler, which reads
        the frames without making Python objects of them: ``sys._current_frames()`` from this
        thread, while the GUI thread was inside Qt (PySide releases the GIL there), crashed the
        interpreter now and then."""
        import faulthandler
        import tempfile

        with tempfile.TemporaryFile("w+", encoding="utf-8") as fh:
            while not self._stop.wait(0.05):
                if time.perf_counter() - self._wall < self.limit:
                    continue
                with self._lock:   # a few samples per stall: dumping every thread's stack holds
                    if len(self._samples) >= 4:   # the GIL, and on a loaded machine every tick is late
                        continue
                fh.seek(0)
                fh.truncate()
                faulthandler.dump_traceback(fh, all_threads=True)
                fh.seek(0)
                frames = _gui_frames(fh.read(), self.gui_ident)
                if frames:
                    sample = _classify(frames)
                    with self._lock:
                        self._samples.append(sample)


def _gui_frames(dump: str, ident: int) -> list:
    """The frames (outermost first) of thread ``ident`` in a faulthandler dump."""
    import re
    from collections import namedtuple

    Frame = namedtuple("Frame", "filename lineno name")
    want = f"0x{ident:016x}"
    for block in dump.split("\n\n"):
        lines = block.strip().splitlines()
        if not lines or want not in lines[0]:
            continue
        out = []
        for line in lines[1:]:
            m = re.match(r'\s*File "(.*)", line (\d+) in (.*)', line)
            if m:
                out.append(Frame(m[1], int(m[2]), m[3].strip()))
        return out[::-1]
    return []


REPORTS: list[Report] = []
