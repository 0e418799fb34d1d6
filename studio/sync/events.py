"""What the rig log says happened in each recording: the record triggers, the sync marks and the
strobe's flashes, on the rig controller's clock.

A recording (a take, or a chart or board capture) is bracketed in the rig log by ``take`` records
(``action`` start/stop, with the REC START/STOP trigger's device time in ``record.t``). Between
them the controller reports every ``STROBE ON … STROBE OFF`` run (:func:`studio.session.riglog.
strobe_runs`): runs of one pulse are **sync marks** (single flashes in the dark lead-in and tail,
:mod:`studio.synth.rig_script`), longer runs are **the strobe**, whose flashes are numbered 0, 1, …
in time order across the recording (docs/interfaces: "Flash indexing"). A flash rises at
``t + phase_ns + k·period_ns`` and lasts ``width_ns``.

Times here are **rig seconds**: the firmware's ``micros()`` / 10⁶ (the clock the virtual rig's
truth uses too). ``micros()`` is 32-bit and wraps every 2³² µs ≈ 71.6 min; device times are
unwrapped in log order, so a shoot longer than that still has one monotone clock.

Which videos belong to a recording: a take's videos carry its name; a chart capture is the
recording ``calibration-<chart>`` and a board sweep ``calibration-board-pair<k>`` (``calibration-board-rig`` the rig-wide one; the names the
capture sequence gives them, :mod:`studio.synth.synthesize`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from studio.session import Session

__all__ = ["RecordingEvents", "recording_events", "recording_videos", "WRAP_US", "SyncEventsError"]

WRAP_US = 2 ** 32  # micros() wraps here


class SyncEventsError(ValueError):
    """The rig log cannot say what happened in a recording (named in the message)."""


@dataclass
class RecordingEvents:
    """A recording's rig-log timeline (rig seconds).

    ``marks_s`` (M,) rising edges of the sync marks; ``flashes_s`` (N,) rising edges of the strobe's
    flashes, numbered 0 … N−1; ``width_s`` the pulse width; ``period_s`` the strobe period (None
    when the strobe never ran); ``trigger_s``/``stop_trigger_s`` REC START/STOP.
    """

    name: str
    trigger_s: float | None
    stop_trigger_s: float | None
    width_s: float
    period_s: float | None
    marks_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    flashes_s: np.ndarray = field(default_factory=lambda: np.zeros(0))

    @property
    def has_strobe(self) -> bool:
        return self.flashes_s.size > 0 or self.marks_s.size > 0

    def pulses(self) -> tuple[np.ndarray, np.ndarray]:
        """Every light pulse in time order: (times (P,), labels (P,) int) with label f ≥ 0 for strobe
        flash f and −1 − m for sync mark m."""
        t = np.concatenate([self.flashes_s, self.marks_s])
        lab = np.concatenate([np.arange(self.flashes_s.size), -1 - np.arange(self.marks_s.size)])
        order = np.argsort(t, kind="stable")
        return t[order], lab[order].astype(int)

    def to_dict(self) -> dict:
        return {"name": self.name, "trigger_s": self.trigger_s, "stop_trigger_s": self.stop_trigger_s,
                "width_s": self.width_s, "period_s": self.period_s, "marks_s": self.marks_s.tolist(),
                "flashes_s": self.flashes_s.tolist()}

    @classmethod
    def from_dict(cls, d: dict) -> "RecordingEvents":
        return cls(str(d["name"]), d.get("trigger_s"), d.get("stop_trigger_s"), float(d["width_s"]),
                   d.get("period_s"), np.asarray(d.get("marks_s", []), float),
                   np.asarray(d.get("flashes_s", []), float))


class _Unwrap:
    """Unwraps 32-bit device µs seen in log order into one monotone clock."""

    def __init__(self):
        self.offset = 0
        self.last: int | None = None

    def __call__(self, us: int) -> int:
        us = int(us) % WRAP_US
        if self.last is not None and us + self.offset < self.last - WRAP_US // 2:
            self.offset += WRAP_US
        value = us + self.offset
        self.last = value
        return value


def recording_events(records: list[dict]) -> dict[str, RecordingEvents]:
    """Recording name → its :class:`RecordingEvents`, from the rig log's records (in log order).

    Strobe runs are attributed to the recording whose take records bracket them; a take started
    but never stopped (a crash) keeps what was logged. A recording logged twice keeps the last.
    """
    unwrap = _Unwrap()
    out: dict[str, dict] = {}
    current: dict | None = None
    run: dict | None = None

    def close_run(pulses: int | None) -> None:
        nonlocal run
        if run is None or current is None:
            run = None
            return
        period, phase, width = run["period_ns"] / 1e9, run["phase_ns"] / 1e9, run["width_ns"] / 1e9
        t0 = run["t_us"] / 1e6 + phase
        current["width"].append(width)
        if pulses == 1:
            current["marks"].append(t0)
        else:
            # a run the log did not see end (pulses None) lasts until the recording's end
            n = pulses if pulses is not None else None
            current["runs"].append((t0, period, n))
        run = None

    for r in records:
        kind = r.get("kind")
        if kind == "take":
            rec = r.get("record") or {}
            t = unwrap(int(rec["t"])) / 1e6 if "t" in rec else None
            name = str(r.get("name", ""))
            if r.get("action") == "start":
                current = {"name": name, "trigger": t, "stop": None, "marks": [], "runs": [], "width": []}
                out[name] = current
            elif r.get("action") == "stop" and current is not None and current["name"] == name:
                close_run(None)
                current["stop"] = t
                current = None
        elif kind == "rx" and r.get("type") == "event":
            f = r.get("fields") or {}
            if r.get("name") == "STROBE ON":
                run = {"t_us": unwrap(int(f["t"])), "period_ns": int(f["period_ns"]),
                       "width_ns": int(f["width_ns"]), "phase_ns": int(f["phase_ns"])}
            elif r.get("name") == "STROBE OFF":
                if "t" in f:
                    unwrap(int(f["t"]))  # keeps the unwrapping in step with the log
                close_run(int(f["pulses"]) if "pulses" in f else None)
    result = {}
    for name, d in out.items():
        flashes: list[float] = []
        period = None
        for t0, per, n in d["runs"]:
            period = per
            if n is None:  # unterminated: up to the record stop (or nothing known)
                end = d["stop"] if d["stop"] is not None else t0
                n = max(int(np.floor((end - t0) / per)) + 1, 1)
            flashes.extend(t0 + per * np.arange(n))
        width = float(np.median(d["width"])) if d["width"] else 0.0
        result[name] = RecordingEvents(name, d["trigger"], d["stop"], width, period,
                                       np.asarray(sorted(d["marks"]), float), np.asarray(flashes, float))
    return result


def recording_videos(session: Session) -> dict[str, dict[str, str]]:
    """Recording name → {camera id: session-relative video path}, for every filmed recording of the
    session (takes, then chart captures, then board sweeps)."""
    m = session.manifest
    out: dict[str, dict[str, str]] = {}
    for t in m.takes:
        out[t.name] = {c: v.path for c, v in t.videos.items()}
    for c in m.calibration.charts:
        out[f"calibration-{c.chart}"] = {cam: v.path for cam, v in c.videos.items()}
    for b in m.calibration.boards:
        out[b.recording] = {cam: v.path for cam, v in b.videos.items()}
    return out
