"""Association of a camera's edges with the rig log's flashes, and the robust regression of the
camera's clock onto the rig's.

Each edge (:mod:`studio.sync.edges`) says: the centre of some flash fell at the exposure boundary
of row ``y`` of frame ``k``,

    t_flash + w/2 = start_r + (k + d)·T + y·τ                                     (1)

with ``start_r`` the recording's start (rig time of frame 0's first row), ``T`` the camera's frame
period, ``τ`` its row time (readout / (rows − 1)) and ``d`` the frames the camera dropped before
``k``. Equation (1) is linear in the unknowns, so the fit is weighted least squares — once each
edge knows *which* flash it is.

**Association.** Every candidate pairing of one edge with one compatible pulse of the rig log (a
ratio "pair" edge with an isolated pulse — a sync mark —, a "rise" with the first pulse of a run,
a "fall" with the last) fixes ``start_r``; the pairing that explains the most other edges within
a few ms wins (a consensus search in the manner of RANSAC, Fischler & Bolles 1981, made exhaustive
because a recording has few edges and few marks). The marks are 2.5 periods apart, so a wrong
pairing is off by more than a period and cannot gather support. Edges that only fit one period or
more away are **dropped frames** (or repeated ones), found as a step in ``d``.

**Regression.** Per camera, jointly over the session's recordings: frame period and readout are
properties of the camera, the start is per recording. Iteratively reweighted least squares with
Huber's weights (Huber 1964; k = 2.5 standard errors) and rejection beyond 6, with each edge's
standard error from its ramp fit plus a floor for what the ramp model leaves out. A "rise" edge
reads the strobe's first flash against the next frame and a "fall" its last against the previous
one; a black level clipped by sensor noise or a tone curve a few % off makes both read a little
less light than they hold, which delays a rise and advances a fall by the same time. Recordings
with both get that offset as one more unknown (``step_bias_s``), so only their mean enters the
clock; the "pair" edges, read as the ratio of a flash's own two parts, have no such bias.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from studio.sync.edges import Edge
from studio.sync.events import RecordingEvents

__all__ = ["Match", "RecordingFit", "CameraFit", "pulse_roles", "associate", "fit_camera",
           "SIGMA_FLOOR_S", "MAX_DROP"]

#: standard-error floor (s) of an edge time, by kind: what the ramp's own error leaves out
#: (H.264 across the ramp, the scene moving between the frames a step edge compares)
SIGMA_FLOOR_S = {"pair": 2e-6, "rise": 8e-6, "fall": 8e-6}
#: frames a camera may drop (or repeat) between two edges and still be followed
MAX_DROP = 3
#: Huber's constant and the rejection limit, in standard errors
HUBER_K = 2.5
REJECT_K = 6.0
#: pulses closer than this many periods form a run (the strobe); farther ones are isolated
RUN_GAP = 1.5


@dataclass
class Match:
    """An edge associated with a pulse: ``label`` as :meth:`RecordingEvents.pulses` (f ≥ 0 strobe
    flash f, −1 − m sync mark m); ``drop`` the frames dropped before it; ``residual_s`` its time
    residual under the fit; ``used`` False when rejected as an outlier."""

    edge: Edge
    label: int
    t_centre: float
    drop: int = 0
    residual_s: float = float("nan")
    sigma_s: float = float("nan")
    used: bool = True


@dataclass
class RecordingFit:
    """One recording of one camera: ``start_s`` and its standard error, the matches, the edges
    nothing explained, the step bias (s; None when not fitted), and the drops as
    [(first file frame after, frames missing, last file frame certainly before)]."""

    recording: str
    start_s: float = float("nan")
    start_sigma_s: float = float("nan")
    matches: list[Match] = field(default_factory=list)
    unmatched: list[Edge] = field(default_factory=list)
    step_bias_s: float | None = None
    drops: list[tuple[int, int, int]] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return bool(np.isfinite(self.start_s))


@dataclass
class CameraFit:
    """A camera's clock: ``frame_period_s``, ``readout_s`` (with standard errors), per recording a
    :class:`RecordingFit`; ``notes`` say what could not be measured and what was assumed."""

    camera: str
    rows: int
    frame_period_s: float = float("nan")
    frame_period_sigma_s: float = float("nan")
    readout_s: float = float("nan")
    readout_sigma_s: float = float("nan")
    recordings: dict[str, RecordingFit] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    chi2_reduced: float = float("nan")

    @property
    def row_time(self) -> float:
        return self.readout_s / max(self.rows - 1, 1)


def pulse_roles(times: np.ndarray, period: float) -> list[str]:
    """Per pulse: "isolated", "first" or "last" of a run, or "inner" (pulses < 1.5 periods apart
    run together)."""
    n = times.size
    out = []
    for i in range(n):
        before = i > 0 and times[i] - times[i - 1] < RUN_GAP * period
        after = i < n - 1 and times[i + 1] - times[i] < RUN_GAP * period
        out.append("inner" if before and after else "last" if before else "first" if after else "isolated")
    return out


_DROP_ORDER = [0] + [d for k in range(1, MAX_DROP + 1) for d in (k, -k)]
_COMPATIBLE = {"pair": ("isolated",), "rise": ("isolated", "first"), "fall": ("isolated", "last")}


def _candidates(events: RecordingEvents, period: float):
    t, lab = events.pulses()
    roles = pulse_roles(t, period)
    centre = t + events.width_s / 2
    by_kind = {k: np.array([i for i, r in enumerate(roles) if r in ok], dtype=int) for k, ok in _COMPATIBLE.items()}
    return centre, lab, by_kind


def _nearest(t_hat: float, kind: str, centre, by_kind) -> tuple[int, float]:
    idx = by_kind[kind]
    if idx.size == 0:
        return -1, np.inf
    r = t_hat - centre[idx]
    j = int(np.argmin(np.abs(r)))
    return int(idx[j]), float(r[j])


def predicted_fraction(start: float, period: float, row_time: float, frames: int, rows: int,
                       times: np.ndarray, width: float) -> np.ndarray:
    """(frames, rows) share of a flash each row of each frame holds under a clock, summed over the
    pulses ``times`` (rising edges, s) of width ``width``."""
    y = np.arange(rows) * row_time
    out = np.zeros((frames, rows))
    for t in times:
        k0 = int(np.floor((t - start - rows * row_time - period) / period))
        for k in range(max(k0, 0), min(k0 + 4, frames)):
            a = start + k * period + y
            out[k] += np.clip((np.minimum(a + period, t + width) - np.maximum(a, t)) / width, 0.0, 1.0)
    return out


def pattern_mismatch(pattern: np.ndarray, start: float, period: float, row_time: float,
                     events: RecordingEvents) -> float:
    """Mean |observed − predicted| lit fraction over a recording's informative rows and frames:
    how well a clock explains everything the frames show, dark frames and lit ones alike."""
    frames, rows = pattern.shape
    t, _ = events.pulses()
    pred = np.minimum(predicted_fraction(start, period, row_time, frames, rows, t, events.width_s), 1.0)
    ok = np.isfinite(pattern)
    if not ok.any():
        return 0.0
    return float(np.mean(np.abs(np.clip(pattern[ok], 0.0, 1.0) - pred[ok])))


def associate(edges: list[Edge], events: RecordingEvents, period: float, row_time: float,
              start: float | None = None, tol: float = 4e-3, trigger: float | None = None,
              pattern: np.ndarray | None = None) -> RecordingFit:
    """Match ``edges`` to the pulses of ``events`` under the clock (period, row_time).

    Without ``start`` the consensus search of the module docstring finds it; with ``start`` (a
    previous fit) edges are matched directly. ``tol`` (s) is the largest residual a match may have.
    ``pattern`` (frames, rows), the lit fraction the frames show (:class:`studio.sync.edges.
    EdgeScan`), settles what edges alone cannot: with only two marks seen, a start 2.5 periods off
    matches them as well (each to its neighbour mark), but predicts the strobe's frames 2.5 frames
    off — among the starts the edges allow, the one that explains the frames best wins.
    Returns a :class:`RecordingFit` with ``start_s`` from the matches (period and row time held).
    """
    fit = RecordingFit(events.name)
    if not edges or not events.has_strobe:
        fit.unmatched = list(edges)
        return fit
    centre, lab, by_kind = _candidates(events, period)
    times = np.array([e.frame * period + e.row * row_time for e in edges])  # edge time − start

    def explain(s: float):
        out = []
        for e, te in zip(edges, times):
            best = None
            for d in _DROP_ORDER:   # the smallest number of dropped frames that explains the edge
                i, r = _nearest(s + te + d * period, e.kind, centre, by_kind)
                if abs(r) < tol:
                    best = (i, d, r)
                    break
            out.append(best)
        return out

    def score(expl) -> tuple[int, int, float]:
        # most edges explained with no drop, then most explained at all, then smallest residuals
        zero = sum(1 for b in expl if b is not None and b[1] == 0)
        anyd = sum(1 for b in expl if b is not None)
        res = sum((b[2] / tol) ** 2 for b in expl if b is not None)
        return zero, anyd, -res

    if start is None:
        cands = []
        order = sorted(range(len(edges)), key=lambda i: (edges[i].kind != "pair", edges[i].sigma))
        for i in order[:8]:
            e = edges[i]
            for j in by_kind[e.kind]:
                s = centre[j] - times[i]
                if trigger is not None and not (trigger - 0.5 <= s <= trigger + 5.0):
                    continue  # a camcorder starts recording after its trigger, within seconds
                if any(abs(s - c[1]) < tol for c in cands):
                    continue
                cands.append((score(explain(s)), s))
        if not cands:
            fit.unmatched = list(edges)
            return fit
        if pattern is not None:
            # the starts the edges support best, judged by everything the frames show
            top = max(c[0][:2] for c in cands)
            shortlist = [c for c in cands if c[0][0] >= top[0] - 1 and c[0][1] >= top[1] - 1]
            miss = [pattern_mismatch(pattern, s, period, row_time, events) for _, s in shortlist]
            best = min(miss)
            # a clearly better explanation of the frames wins; among equals, the edges decide
            close = [c for c, m in zip(shortlist, miss) if m <= best + 0.01]
            start = max(close, key=lambda c: c[0])[1]
        else:
            start = max(cands, key=lambda c: (c[0], -abs(c[1] - (trigger + 0.1)) if trigger is not None else 0.0))[1]
    expl = explain(start)
    _assign(fit, edges, expl, centre, lab)
    _segment_drops(fit)
    # start from the no-drop matches (period and row time held)
    zero = [m for m in fit.matches if m.drop == 0] or fit.matches
    if zero:
        r = np.array([m.t_centre - (m.edge.frame + m.drop) * period - m.edge.row * row_time for m in zero])
        fit.start_s = float(np.median(r))
    return fit


def _assign(fit: RecordingFit, edges, expl, centre, lab) -> None:
    seen: dict[int, Match] = {}
    for e, b in zip(edges, expl):
        if b is None:
            fit.unmatched.append(e)
            continue
        i, d, r = b
        m = Match(e, int(lab[i]), float(centre[i]), d)
        # one edge per pulse and kind: a second is a duplicate detection (keep the sharper)
        key = (i, e.kind)
        if key in seen:
            other = seen[key]
            if e.sigma < other.edge.sigma:
                fit.unmatched.append(other.edge)
                fit.matches[fit.matches.index(other)] = m
                seen[key] = m
            else:
                fit.unmatched.append(e)
            continue
        seen[key] = m
        fit.matches.append(m)
    fit.matches.sort(key=lambda m: (m.edge.frame, m.edge.row))


def _segment_drops(fit: RecordingFit) -> None:
    """Make the drop offsets a step function of the file frame (the camera's frame count only grows
    as frames go missing); an edge whose offset breaks the order is not trusted."""
    ms = fit.matches
    if not ms:
        return
    # the reference is the earliest run of edges: frame 0's clock is what the first frames show
    base = ms[0].drop
    for m in ms:
        m.drop -= base
    keep, current = [], 0
    for m in ms:
        if m.drop == current:
            keep.append(m)
        else:
            # a new segment starts only with a pair or with two agreeing edges
            later = [x for x in ms if x.edge.frame >= m.edge.frame and x.drop == m.drop]
            if m.edge.kind == "pair" or len(later) >= 2:
                # every edge reads frames k − 1 and k: the drop lies after the previous segment's
                # last frame and before this edge's first
                fit.drops.append((m.edge.frame - 1, m.drop - current, keep[-1].edge.frame if keep else 0))
                current = m.drop
                keep.append(m)
            else:
                fit.unmatched.append(m.edge)
    fit.matches = keep


def _design(fits: dict[str, RecordingFit], rec_names: list[str], bias_recs: list[str]):
    rows, target, sig0, meta = [], [], [], []
    nr, nb = len(rec_names), len(bias_recs)
    for r, name in enumerate(rec_names):
        for m in fits[name].matches:
            a = np.zeros(nr + 2 + nb)
            a[r] = 1.0
            a[nr] = m.edge.frame + m.drop
            a[nr + 1] = m.edge.row
            if name in bias_recs and m.edge.kind in ("rise", "fall"):
                a[nr + 2 + bias_recs.index(name)] = 1.0 if m.edge.kind == "rise" else -1.0
            rows.append(a)
            target.append(m.t_centre)
            sig0.append(m.edge.sigma)
            meta.append(m)
    return np.array(rows), np.array(target), np.array(sig0), meta


def _solve(fits, rec_names, bias_recs, row_time0, fix: dict[str, float]):
    """Weighted IRLS of equation (1) over the camera's matches; returns (params, cov, chi2r)."""
    A, t, srow, meta = _design(fits, rec_names, bias_recs)
    if A.size == 0:
        return None
    nr = len(rec_names)
    free = np.ones(A.shape[1], dtype=bool)
    offset = np.zeros(t.size)
    if "period" in fix:
        free[nr] = False
        offset += A[:, nr] * fix["period"]
    if "row_time" in fix:
        free[nr + 1] = False
        offset += A[:, nr + 1] * fix["row_time"]
    Af = A[:, free]
    y = t - offset
    floor = np.array([SIGMA_FLOOR_S[m.edge.kind] for m in meta])
    usable = np.array([m.used for m in meta])
    # the standard error of an edge time: its row's, at the row time, with the floor
    sigma = np.sqrt((srow * row_time0) ** 2 + floor ** 2)
    w = np.ones(t.size)
    p = None
    for _ in range(30):
        ww = np.where(usable, w / sigma ** 2, 0.0)
        if np.count_nonzero(ww) < Af.shape[1]:
            return None
        M = Af.T @ (Af * ww[:, None])
        if np.linalg.matrix_rank(M) < Af.shape[1]:
            return None
        p_new = np.linalg.solve(M, Af.T @ (ww * y))
        z = (y - Af @ p_new) / sigma
        w = np.where(np.abs(z) <= HUBER_K, 1.0, HUBER_K / np.maximum(np.abs(z), 1e-12))
        if p is not None and np.allclose(p, p_new, rtol=0, atol=1e-10):
            p = p_new
            break
        p = p_new
    resid = y - Af @ p
    z = resid / sigma
    dof = max(int(usable.sum()) - Af.shape[1], 1)
    chi2r = float(np.sum((z[usable]) ** 2) / dof)
    ww = np.where(usable, w / sigma ** 2, 0.0)
    cov = np.linalg.inv(Af.T @ (Af * ww[:, None])) * max(chi2r, 1.0)
    full = np.zeros(A.shape[1])
    full[free] = p
    if "period" in fix:
        full[nr] = fix["period"]
    if "row_time" in fix:
        full[nr + 1] = fix["row_time"]
    cov_full = np.zeros((A.shape[1], A.shape[1]))
    cov_full[np.ix_(free, free)] = cov
    for m, r, s in zip(meta, resid, sigma):
        m.residual_s = float(r)
        m.sigma_s = float(s)
    return full, cov_full, chi2r, meta, z


def fit_camera(camera: str, rows: int, edges: dict[str, list[Edge]], events: dict[str, RecordingEvents],
               nominal_period: float, *, frames: dict[str, int] | None = None,
               width_rows: float | None = None, patterns: dict[str, np.ndarray] | None = None) -> CameraFit:
    """Fit one camera's clock over its recordings (module docstring).

    ``edges`` recording → the camera's edges; ``events`` recording → its rig-log events;
    ``nominal_period`` the camera's nominal frame period (s); ``width_rows`` the ramps' measured
    width (rows), for the first guess of the row time (default: from the edges' widths);
    ``patterns`` recording → the lit fraction its frames show (for :func:`associate`).
    """
    patterns = patterns or {}
    cf = CameraFit(camera, rows)
    flash_w = np.median([ev.width_s for ev in events.values() if ev.width_s > 0] or [0.002])
    widths = [e.width for es in edges.values() for e in es if e.kind == "pair"] or \
             [e.width for es in edges.values() for e in es]
    if width_rows is None and widths:
        width_rows = float(np.median(widths))
    if width_rows:
        row_time = flash_w / width_rows
    else:
        row_time = 0.85 * nominal_period / max(rows - 1, 1)
        cf.notes.append("no ramp to measure the readout from: started from 85 % of the frame")
    period = nominal_period
    names = [r for r in edges if r in events]
    fixed: dict[str, float] = {}
    fits: dict[str, RecordingFit] = {}
    for name in names:
        fits[name] = associate(edges[name], events[name], period, row_time, trigger=events[name].trigger_s,
                               pattern=patterns.get(name))
    for it in range(6):
        ok = [n for n in names if fits[n].matches]
        if not ok:
            break
        bias = [n for n in ok if {"rise", "fall"} <= {m.edge.kind for m in fits[n].matches}]
        fixed = {}
        sol = _solve(fits, ok, bias, row_time, fixed)
        if sol is None:
            # too few edges for the period and the readout together: hold the period nominal
            fixed = {"period": period}
            sol = _solve(fits, ok, bias, row_time, fixed)
        if sol is None:
            fixed = {"period": period, "row_time": row_time}
            sol = _solve(fits, ok, bias, row_time, fixed)
        if sol is None:
            break
        p, cov, chi2r, meta, z = sol
        nr = len(ok)
        new_period, new_row_time = float(p[nr]), float(p[nr + 1])
        # reject what the robust fit calls outliers (beyond 6 standard errors)
        changed = False
        for m, zi in zip(meta, z):
            use = abs(zi) <= REJECT_K
            if use != m.used:
                m.used = use
                changed = True
        for i, n in enumerate(ok):
            fits[n].start_s = float(p[i])
            fits[n].start_sigma_s = float(np.sqrt(cov[i, i]))
            fits[n].step_bias_s = float(p[nr + 2 + bias.index(n)]) if n in bias else None
        cf.frame_period_s, cf.readout_s = new_period, new_row_time * (rows - 1)
        cf.frame_period_sigma_s = float(np.sqrt(cov[nr, nr]))
        cf.readout_sigma_s = float(np.sqrt(cov[nr + 1, nr + 1])) * (rows - 1)
        cf.chi2_reduced = chi2r
        moved = abs(new_period - period) > 1e-9 or abs(new_row_time - row_time) > 1e-9
        period, row_time = new_period, new_row_time
        # re-associate with the joint clock and a tight tolerance: edges the loose search missed
        # join, and edges a period off become drops
        regrouped = False
        for n in names:
            s0 = fits[n].start_s if fits[n].ok else None
            tol = 4e-3 if s0 is None else 5e-4
            new = associate(edges[n], events[n], period, row_time, start=s0, tol=tol, trigger=events[n].trigger_s,
                            pattern=patterns.get(n))
            if s0 is not None:
                new.start_s, new.start_sigma_s, new.step_bias_s = fits[n].start_s, fits[n].start_sigma_s, fits[n].step_bias_s
            old_used = {(id(m.edge)): m.used for m in fits[n].matches}
            for m in new.matches:
                m.used = old_used.get(id(m.edge), True)
            if [(id(m.edge), m.label, m.drop) for m in new.matches] != \
               [(id(m.edge), m.label, m.drop) for m in fits[n].matches]:
                regrouped = True
            fits[n] = new
        if not (changed or moved or regrouped):
            break
    if "period" in fixed:
        cf.notes.append("too few edges to measure the frame period: the nominal period was held")
    if "row_time" in fixed:
        cf.notes.append("too few edges to measure the readout: it was taken from the ramps' width")
    # matches carry residuals of the last solve
    final = [n for n in names if fits[n].matches]
    if final:
        bias = [n for n in final if fits[n].step_bias_s is not None]
        sol = _solve(fits, final, bias, row_time, fixed)
        if sol is not None:
            p, cov, chi2r, meta, z = sol
            nr = len(final)
            for i, n in enumerate(final):
                fits[n].start_s = float(p[i])
                fits[n].start_sigma_s = float(np.sqrt(cov[i, i]))
            cf.frame_period_s, cf.readout_s = float(p[nr]), float(p[nr + 1]) * (rows - 1)
            cf.frame_period_sigma_s = float(np.sqrt(cov[nr, nr]))
            cf.readout_sigma_s = float(np.sqrt(cov[nr + 1, nr + 1])) * (rows - 1)
            cf.chi2_reduced = chi2r
    cf.recordings = fits
    if frames is not None:
        for n, f in fits.items():
            f.drops = [(a, c, b) for a, c, b in f.drops if a < frames.get(n, 10 ** 9)]
    return cf
