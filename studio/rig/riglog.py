"""The session's rig log: every command, reply, event and state change, timestamped, as JSON lines.

One record per line, written and flushed at once (a crash loses nothing already logged). Every
record has ``t`` (host wall clock, Unix seconds), ``mono`` (host monotonic clock, seconds) and
``kind``; device-stamped lines also carry ``t_dev_us`` (the firmware's µs clock), so later stages
can map device time to host time (from PING/STATUS round trips) and align takes with the strobe
(``STROBE ON`` gives the start, period and phase of every flash).

Kinds: ``tx`` (a request sent; ``attempt`` > 1 for a resend), ``rx`` (a reply or event
received), ``rx-bad`` (bytes that were not protocol: noise, a corrupted line), ``state``
(client state machine), ``take`` (take start/stop with name and expression), ``note``.
"""

from __future__ import annotations

import json
import threading
import time
from pathlib import Path
from typing import Any, Callable

DEFAULT_NAME = "rig-log.jsonl"


def resolve_log_path(path: str | Path) -> Path:
    """A directory (existing, or named without a suffix) → ``<dir>/rig-log.jsonl``; else the file."""
    p = Path(path)
    if p.is_dir() or (not p.exists() and not p.suffix):
        return p / DEFAULT_NAME
    return p


class RigLog:
    """Append-only JSON-lines writer, safe to call from any thread.

    ``clock`` (optional) returns the ``(t, mono)`` pair stamped on each record; the default is
    the host's ``(time.time(), time.monotonic())``. The virtual rig passes its simulated clock
    so synthetic sessions get rig logs in exactly this format.
    """

    def __init__(self, path: str | Path, clock: Callable[[], tuple[float, float]] | None = None):
        self.path = resolve_log_path(path)
        self._clock = clock or (lambda: (time.time(), time.monotonic()))
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._fh = open(self.path, "a", encoding="utf-8", buffering=1)
        self._lock = threading.Lock()

    def write(self, kind: str, **fields: Any) -> dict:
        t, mono = self._clock()
        record = {"t": round(t, 6), "mono": round(mono, 6), "kind": kind}
        record.update(fields)
        text = json.dumps(record, separators=(",", ":"), default=str)
        with self._lock:
            if not self._fh.closed:
                self._fh.write(text + "\n")
                self._fh.flush()
        return record

    def close(self) -> None:
        with self._lock:
            self._fh.close()

    def __enter__(self) -> "RigLog":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def read_rig_log(path: str | Path) -> list[dict]:
    """All records of a rig log (a truncated last line, from a crash mid-write, is skipped)."""
    out = []
    with open(resolve_log_path(path), encoding="utf-8") as fh:
        for line in fh:
            line = line.strip()
            if not line:
                continue
            try:
                out.append(json.loads(line))
            except json.JSONDecodeError:
                continue
    return out
