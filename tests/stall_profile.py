"""What the GUI thread was doing when the heartbeat was late: an opt-in stall profiler.

Set ``STUDIO_STALL_PROFILE=1`` (or a file path) and every test with the heartbeat
(tests/heartbeat.py) also runs a sampler thread that reads the GUI thread's Python stack every
``STUDIO_STALL_SAMPLE_MS`` (default 3 ms) together with the GUI thread's own CPU clock
(``time.pthread_getcpuclockid``). When a heartbeat gap holds more than ``STUDIO_STALL_MS``
(default 30 ms) of GUI-thread CPU, or more than that of wall time, the samples inside the gap are
kept as one :class:`StallTrace`: its CPU and wall time, how many samples found the GUI thread on
the CPU (its CPU clock moved since the previous sample) and how many found it waiting or starved,
the garbage collections that ran in it (``gc.callbacks``: generation, ms) and the stacks, merged
and counted. The report (``stall-profile.txt`` beside the run's working directory, or the given
path) lists every trace of every test, worst first; the terminal summary prints the worst few.

How to read a trace: a Python frame names which call was running — a ``paint`` of a pyqtgraph
item, ``setData``, a ``repaint()`` of a step, an import (``<frozen importlib._bootstrap>``), a
slot; when the innermost frame is an event-loop wait (``qtbot.wait``, ``waitUntil``) the time was
in Qt's C++ (layout, painting of plain widgets) with no Python frame above it. CPU on / wall: a
gap whose GUI-thread CPU is far below its wall time was the machine being busy (another process
had the core), not the studio's work; a gap whose CPU ≈ wall is the studio's.

The stacks are read with ``faulthandler.dump_traceback`` (as the heartbeat's monitor does):
``sys._current_frames()`` from another thread crashed the interpreter while the GUI thread was
inside Qt. The sampler holds the GIL for ≈ 0.1 ms per sample, so a profiled run is a little
slower than an unprofiled one: use it to find a stall, then measure without it.
"""

from __future__ import annotations

import gc
import os
import tempfile
import threading
import time
from collections import Counter, deque
from dataclasses import dataclass, field
from pathlib import Path

ENV = "STUDIO_STALL_PROFILE"


def enabled() -> bool:
    return bool(os.environ.get(ENV))


@dataclass
class StallTrace:
    test: str
    cpu_s: float           # GUI-thread CPU time in the gap
    wall_s: float          # wall time of the gap
    samples: int           # stack samples taken in it
    on_cpu: int            # of which found the GUI thread's CPU clock moving
    gcs: list[tuple[int, float]] = field(default_factory=list)   # (generation, seconds)
    stacks: Counter = field(default_factory=Counter)             # merged stack text → samples

    def text(self, depth: int = 14) -> str:
        gcs = ", ".join(f"gen{g} {s * 1000:.0f} ms" for g, s in self.gcs) or "none"
        head = (f"{self.cpu_s * 1000:6.1f} ms CPU / {self.wall_s * 1000:6.1f} ms wall, {self.samples} samples "
                f"({self.on_cpu} on CPU), gc: {gcs} — {self.test}")
        lines = [head]
        for stack, n in self.stacks.most_common(4):
            lines.append(f"    ×{n}")
            lines.extend(f"      {f}" for f in stack.split("\n")[-depth:])
        return "\n".join(lines)


TRACES: list[StallTrace] = []


def _short(path: str) -> str:
    for mark in ("/site-packages/", "/studio/", "/tests/", "/lib/python3"):
        if mark in path:
            return (mark.strip("/") + "/" if mark != "/site-packages/" else "") + path.split(mark, 1)[1]
    return path


class StallProfiler:
    """Samples thread ``ident``'s stack and CPU clock every ``interval_s`` into a ring buffer;
    :meth:`gap` keeps the samples of a heartbeat gap that crossed ``threshold_s``."""

    def __init__(self, ident: int, test: str, threshold_s: float | None = None,
                 interval_s: float | None = None):
        self.ident, self.test = ident, test
        self.threshold = threshold_s if threshold_s is not None else float(os.environ.get("STUDIO_STALL_MS", 30)) / 1000
        self.interval = interval_s if interval_s is not None else float(os.environ.get("STUDIO_STALL_SAMPLE_MS", 3)) / 1000
        self.clock = time.pthread_getcpuclockid(ident)
        self.samples: deque = deque(maxlen=4000)   # (wall, gui cpu, raw stack text)
        self.gcs: deque = deque(maxlen=500)        # (start wall, seconds, generation)
        self._gc_start: float | None = None
        self._stop = threading.Event()

    # -- sampling ------------------------------------------------------------------------------
    def start(self) -> "StallProfiler":
        gc.callbacks.append(self._on_gc)
        self._thread = threading.Thread(target=self._sample, name="stall-profiler", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(1.0)
        if self._on_gc in gc.callbacks:
            gc.callbacks.remove(self._on_gc)

    def _on_gc(self, phase: str, info: dict) -> None:
        if threading.get_ident() != self.ident:
            return
        if phase == "start":
            self._gc_start = time.perf_counter()
        elif self._gc_start is not None:
            self.gcs.append((self._gc_start, time.perf_counter() - self._gc_start, info.get("generation", -1)))
            self._gc_start = None

    def _sample(self) -> None:
        import faulthandler

        want = f"0x{self.ident:016x}"
        with tempfile.TemporaryFile("w+", encoding="utf-8") as fh:
            while not self._stop.wait(self.interval):
                fh.seek(0)
                fh.truncate()
                cpu = time.clock_gettime(self.clock)
                faulthandler.dump_traceback(fh, all_threads=True)
                wall = time.perf_counter()
                fh.seek(0)
                for block in fh.read().split("\n\n"):   # kept raw: parsed only for a stall
                    if want in block[:80]:
                        self.samples.append((wall, cpu, block))
                        break

    # -- a heartbeat gap -----------------------------------------------------------------------
    def gap(self, start: float, end: float, cpu_s: float) -> None:
        """The heartbeat's gap between two ticks (``perf_counter`` times) with ``cpu_s`` of GUI
        thread in it: kept when either time crosses the threshold."""
        if cpu_s < self.threshold and end - start < self.threshold:
            return
        inside = [s for s in list(self.samples) if start <= s[0] <= end]
        prev = [s for s in list(self.samples) if s[0] < start]
        last_cpu = prev[-1][1] if prev else None
        trace = StallTrace(self.test, cpu_s, end - start, len(inside), 0)
        for _wall, cpu, block in inside:
            if last_cpu is not None and cpu > last_cpu:
                trace.on_cpu += 1
            last_cpu = cpu
            trace.stacks[_frames(block)] += 1
        trace.gcs = [(g, s) for t0, s, g in list(self.gcs) if start <= t0 <= end]
        TRACES.append(trace)


def _frames(block: str) -> str:
    """A faulthandler block → its frames, outermost first, one ``file:line function`` a line,
    without the test runner's frames below the test."""
    import re

    out = []
    for line in block.strip().splitlines()[1:]:
        m = re.match(r'\s*File "(.*)", line (\d+) in (.*)', line)
        if m:
            out.append(f"{_short(m[1])}:{m[2]} {m[3].strip()}")
    out.reverse()
    cut = max((i for i, f in enumerate(out) if f.startswith(("_pytest/", "pluggy/"))), default=-1)
    return "\n".join(out[cut + 1:])


def write_report(terminal=None) -> Path | None:
    """Write every kept trace, worst CPU first (and the worst few to ``terminal``)."""
    if not TRACES:
        return None
    value = os.environ.get(ENV, "1")
    path = Path("stall-profile.txt" if value == "1" else value)
    worst = sorted(TRACES, key=lambda t: -t.cpu_s)
    busy = [t for t in worst if t.cpu_s >= 0.5 * t.wall_s]
    starved = [t for t in worst if t.cpu_s < 0.5 * t.wall_s]
    body = [f"{len(TRACES)} heartbeat gaps over the threshold; {len(busy)} mostly on the GUI thread's CPU, "
            f"{len(starved)} mostly waiting or starved (CPU < half the wall time)", ""]
    body += [t.text() + "\n" for t in worst]
    path.write_text("\n".join(body), encoding="utf-8")
    if terminal is not None:
        terminal.section("GUI stall profile (STUDIO_STALL_PROFILE)")
        terminal.write_line(f"{body[0]}; full traces in {path.resolve()}")
        for t in busy[:5]:
            terminal.write_line(t.text(depth=6))
    return path
