"""Faults provoked for real in the fault tests (issue 14 §4)."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def garble_h264(path: str | Path, seed: int = 0) -> None:
    """Overwrite the payload of every video packet of an MP4 with random bytes, in place: the
    container (moov, sample tables, packet sizes and the first 8 bytes of each packet: length
    prefix and NAL header) stays intact, so the file opens and demuxes, and FFmpeg's decoder
    fails (``av.error.InvalidDataError``) — a corrupt card or a bad copy."""
    import av

    path = Path(path)
    with av.open(str(path)) as c:
        packets = [(p.pos, p.size) for p in c.demux(c.streams.video[0]) if p.size and p.pos is not None]
    data = bytearray(path.read_bytes())
    rng = np.random.default_rng(seed)
    for pos, size in packets:
        data[pos + 8:pos + size] = rng.integers(0, 256, size - 8, dtype=np.uint8).tobytes()
    path.write_bytes(bytes(data))


def kill_when_recorded(proc, ledger: str | Path, recorded, on_poll=None) -> None:
    """SIGKILL ``proc`` (a ``studio run`` subprocess) as soon as ``recorded(ledger_dict)`` is true
    for its pipeline ledger — a power cut mid-run at a known point. The ledger is read as it is
    written (a partial or missing file is read again); ``on_poll()`` runs at every poll (e.g. to
    note the process's children). Returns when the process has ended; a wait for an event, not
    a wall-clock limit."""
    import json
    import os
    import signal
    import subprocess

    ledger = Path(ledger)
    while proc.poll() is None:
        if on_poll is not None:
            on_poll()
        try:
            if recorded(json.loads(ledger.read_text())):
                break
        except (OSError, ValueError):
            pass
        try:
            proc.wait(0.05)
        except subprocess.TimeoutExpired:
            pass
    if proc.poll() is None:
        if on_poll is not None:
            on_poll()
        os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
