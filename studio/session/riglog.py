"""The session's rig log, read for what later stages need: take windows and strobe timing.

The log is the JSON-lines file :class:`studio.rig.riglog.RigLog` writes during a shoot (record
format there; events in ``docs/rig-protocol.md``). A take is bracketed by ``take`` records with
``action`` ``start``/``stop``; the strobe's flashes follow from the ``STROBE ON`` event
(``t`` device µs, ``period_ns``, ``phase_ns``, ``width_ns``): flash *k* rises at
``t + phase_ns + k·period_ns``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from studio.rig.riglog import read_rig_log

__all__ = ["read_records", "take_windows", "StrobeRun", "strobe_runs"]


def read_records(path: str | Path) -> list[dict]:
    """All records of a rig log file (a truncated last line is skipped)."""
    return read_rig_log(path)


def take_windows(records: list[dict]) -> dict[str, tuple[float, float | None]]:
    """Take name → (start, stop) host wall-clock seconds; stop is None for an unfinished take."""
    out: dict[str, tuple[float, float | None]] = {}
    for r in records:
        if r.get("kind") != "take":
            continue
        name = str(r.get("name", ""))
        if r.get("action") == "start":
            out[name] = (float(r["t"]), None)
        elif r.get("action") == "stop" and name in out:
            out[name] = (out[name][0], float(r["t"]))
    return out


@dataclass(frozen=True)
class StrobeRun:
    """One strobe run from the log: device start time and flash timing."""

    t_dev_us: int        # device clock of STROBE ON
    host_t: float        # host wall clock when the event was logged
    period_ns: int
    width_ns: int
    phase_ns: int
    pulses: int | None   # from the matching STROBE OFF (None if the log ends first)

    def flash_dev_us(self, k: int) -> float:
        """Device time (µs) of the rising edge of flash ``k`` (0-based)."""
        return self.t_dev_us + (self.phase_ns + k * self.period_ns) / 1000.0


def strobe_runs(records: list[dict]) -> list[StrobeRun]:
    """Every STROBE ON … STROBE OFF run in the log, in order."""
    runs: list[StrobeRun] = []
    open_run: dict | None = None
    for r in records:
        if r.get("kind") != "rx" or r.get("type") != "event":
            continue
        f = r.get("fields") or {}
        if r.get("name") == "STROBE ON":
            open_run = {"t_dev_us": int(f["t"]), "host_t": float(r["t"]), "period_ns": int(f["period_ns"]),
                        "width_ns": int(f["width_ns"]), "phase_ns": int(f["phase_ns"])}
        elif r.get("name") == "STROBE OFF" and open_run is not None:
            runs.append(StrobeRun(**open_run, pulses=int(f.get("pulses", 0))))
            open_run = None
    if open_run is not None:
        runs.append(StrobeRun(**open_run, pulses=None))
    return runs
