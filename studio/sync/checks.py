"""What a fitted clock says about each flash of a recording in one camera, and what it cannot
explain: the flags of strobe synchronisation.

With the clock (:class:`studio.sync.clock.FrameClock`) every pulse of the rig log has a predicted
place in the frames: which rows of which frames hold which part of it. Comparing that with what
the rows show (:class:`studio.sync.edges.EdgeScan`'s lit fraction):

* a pulse is **seen** when the rows predicted to hold it whole are lit, **missing** when they are
  dark (the LED did not fire, or something covered the camera), **partial** / **not recorded**
  when the camera was not recording all of it (a camera started late or stopped early), and
  **uncertain** when it falls where the camera dropped a frame that no edge locates;
* rows lit where no pulse of the log falls are **light not in the rig log** (an extra flash, a
  lamp); rows holding twice a flash's light are a **duplicated flash**.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from studio.sync.clock import FrameClock
from studio.sync.edges import EdgeScan
from studio.sync.events import RecordingEvents

__all__ = ["PulseStatus", "Checks", "check_recording"]

#: a pulse counts as recorded where the file's frames hold this share of it in every row
FULL = 0.999
#: linear light below which a row's level is noise (≈ MIN_CONTRAST of the edge scan)
MIN_LIGHT = 0.002


@dataclass
class PulseStatus:
    """One pulse in one camera: ``label`` (f ≥ 0 flash, −1 − m mark), ``time_s`` its rising edge,
    ``status`` (module docstring), ``frames`` the file frames holding it, ``lit`` the median lit
    fraction of its rows (NaN when not measurable), ``split_row`` where it splits (None: blanking)."""

    label: int
    time_s: float
    status: str
    frames: list[int]
    lit: float
    split_row: float | None


@dataclass
class Checks:
    pulses: list[PulseStatus] = field(default_factory=list)
    unexplained_frames: list[int] = field(default_factory=list)
    doubled_frames: list[int] = field(default_factory=list)

    def of(self, status: str, marks: bool | None = None) -> list[PulseStatus]:
        return [p for p in self.pulses if p.status == status and (marks is None or (p.label < 0) == marks)]


def check_recording(clock: FrameClock, events: RecordingEvents, scan: EdgeScan,
                    uncertain: list[tuple[int, int]] = ()) -> Checks:
    """Compare every pulse of ``events`` with the frames (module docstring).

    ``uncertain``: inclusive ranges of file frames whose place in the camera's frame count is not
    known (a dropped frame between two edges).
    """
    out = Checks()
    t, lab = events.pulses()
    w = events.width_s
    n, rows = clock.frames, clock.rows
    frac = scan.fraction
    informative = np.isfinite(frac)
    predicted = np.zeros((n, rows))
    bad = set()
    for a, b in uncertain:
        bad.update(range(a, b + 1))
    # where no neighbouring frame saw light (a pulse in the dark lead-in or tail that never lit),
    # a row's level is judged against the recording's fully lit level instead
    if scan.rows is not None:
        with np.errstate(invalid="ignore", divide="ignore"):
            span = np.where(scan.vote & (scan.lit - scan.dark > MIN_LIGHT), scan.lit - scan.dark, np.nan)
            against_lit = (scan.rows.astype(np.float64) - scan.dark) / span
    else:
        against_lit = np.full((n, rows), np.nan)
    for ti, li in zip(t, lab):
        ks = clock.frames_of(float(ti), w)
        cover = np.zeros(rows)
        lit_vals = []
        for k in ks:
            wk = clock.weights(k, float(ti), w)
            predicted[k] += wk
            cover += wk
            sel = (wk >= 0.9) & informative[k]
            if sel.any():
                lit_vals.append(frac[k, sel])
            else:
                sel = (wk >= 0.9) & np.isfinite(against_lit[k])
                if sel.any():
                    lit_vals.append(against_lit[k, sel])
        lit = float(np.median(np.concatenate(lit_vals))) if lit_vals else float("nan")
        kc, yc = clock.split(float(ti) + w / 2)
        split = yc if 0 <= yc <= rows - 1 else None
        if cover.max() < 1 - FULL:
            status = "not recorded"
        elif cover.min() < FULL:
            status = "partial"
        elif any(k in bad for k in ks):
            status = "uncertain"
        elif not np.isfinite(lit):
            status = "seen" if scan.status == "ok" and not informative.any() else "unmeasured"
        elif lit >= 0.5:
            status = "seen"
        elif lit < 0.25:
            status = "missing"
        else:
            status = "faint"
        out.pulses.append(PulseStatus(int(li), float(ti), status, [int(k) for k in ks], lit, split))
    if scan.status == "ok":
        level = scan.rows.astype(np.float64) - scan.dark
        for k in range(n):
            inf = informative[k]
            m = int(inf.sum())
            if m == 0 or k in bad:
                continue
            extra = inf & (predicted[k] < 0.05) & (frac[k] > 0.5)
            if extra.sum() >= max(0.1 * m, 3):
                out.unexplained_frames.append(k)
            # twice the light of both neighbouring frames where all three should hold one flash,
            # in a band that reaches the top or the bottom row (a flash splits there) and where
            # the neighbours agree with each other (the scene is still: a board sweeping into
            # a band of rows brightens it as much)
            if 0 < k < n - 1:
                one = (np.abs(predicted[k - 1:k + 2] - 1.0) < 0.05).all(axis=0)
                a, b = level[k - 1], level[k + 1]
                with np.errstate(invalid="ignore", divide="ignore"):
                    still = np.abs(a - b) <= 0.2 * np.maximum(a, b)
                    doubled = inf & one & still & (level[k] > 1.6 * np.maximum(a, b)) & (level[k] > 10 * MIN_LIGHT)
                if doubled.sum() >= max(0.1 * m, 3) and _band_at_edge(doubled, inf):
                    out.doubled_frames.append(k)
    return out



def _band_at_edge(mask: np.ndarray, informative: np.ndarray) -> bool:
    """Whether the flagged rows form one band reaching the first or last informative row (with
    10 % of the informative rows allowed to disagree)."""
    rows = np.flatnonzero(informative)
    if rows.size == 0:
        return False
    m = mask[rows]
    n = m.size
    top = np.argmin(m) if not m.all() else n          # length of the leading run
    bottom = np.argmin(m[::-1]) if not m.all() else n
    return max(top, bottom) >= 0.9 * m.sum()
