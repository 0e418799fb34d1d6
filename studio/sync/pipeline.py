"""Strobe synchronisation of a session: the engine step behind ``studio sync`` and the review.

For every recording (take, chart capture, board sweep) and camera: decode the video into per-row
linear levels (:mod:`studio.sync.profiles`), find its edges (:mod:`studio.sync.edges`), fit each
camera's clock over all its recordings at once (:mod:`studio.sync.fit`: frame period and readout
are the camera's, the start is the recording's), check every pulse of the rig log against the
frames (:mod:`studio.sync.checks`) and store the result (:mod:`studio.sync.store`).

A camera whose video cannot be read, or whose recording cannot be fitted, gets a status and a
warning naming the recording and camera and what to do; the other cameras are synced, and a fit
stored earlier for the failing camera is kept (nothing synchronised before is lost).
"""

from __future__ import annotations

import datetime as _dt
import threading
import time
from concurrent.futures import ThreadPoolExecutor, wait
from dataclasses import dataclass, field

import numpy as np

from studio import __version__
from studio.session import Session
from studio.sync.checks import check_recording
from studio.sync.clock import FrameClock
from studio.sync.edges import Edge, EdgeScan, refit_edges, scan_edges
from studio.sync.errors import SyncInputError, SyncNotFoundError, SyncStoreError
from studio.sync.events import RecordingEvents, recording_events, recording_videos
from studio.sync.fit import CameraFit, RecordingFit, fit_camera
from studio.sync.profiles import RowProfiles, row_profiles
from studio.sync.result import CameraSync, Drop, RecordingSync
from studio.sync.store import load_recording_sync, save_recording_sync
from studio.sync.tone import CameraTone, camera_tone

__all__ = ["SyncRun", "sync_session", "READOUT_GUESS"]

#: first guess of the readout as a share of the frame (camcorders: ≈ 0.85, Bradley et al. 2009 §3):
#: sizes the first edge windows only; the ramps' measured width replaces it
READOUT_GUESS = 0.85


@dataclass
class SyncRun:
    """What a run synchronised: ``recordings`` name → :class:`RecordingSync` (as stored);
    ``seconds`` wall time."""

    session: Session
    recordings: dict[str, RecordingSync] = field(default_factory=dict)
    seconds: float = 0.0

    def warnings(self) -> list[str]:
        """Every warning, once: the same camera's same warning in several recordings (a camera
        without radiometric calibration warns in every recording) becomes one line naming the
        recordings, so a 9-recording session does not print 54 lines for 6 cameras."""
        groups: dict[str, list[str]] = {}   # warning without its recording → recordings
        for name, rs in self.recordings.items():
            prefix = f"recording {name!r}, "
            for c in rs.cameras.values():
                for w in c.warnings:
                    if w.startswith(prefix):
                        groups.setdefault(w[len(prefix):], []).append(name)
                    else:
                        groups.setdefault(w, [])
        out = []
        for text, recs in groups.items():
            if not recs:
                out.append(text)
            else:
                out.append(f"recording{'s' if len(recs) > 1 else ''} {', '.join(repr(r) for r in recs)}, {text}")
        return out

    def summary_rows(self) -> list[dict]:
        """One row per recording and camera (for tables and ``--json``)."""
        rows = []
        for name, rs in self.recordings.items():
            for cam, c in rs.cameras.items():
                rows.append({"recording": name, "camera": cam, "status": c.status, "start_s": c.start_s,
                             "frame_period_s": c.frame_period_s, "readout_s": c.readout_s,
                             "start_sigma_us": None if c.start_sigma_s is None else c.start_sigma_s * 1e6,
                             "flashes": len(c.flashes), "flashes_logged": int(rs.events.flashes_s.size),
                             "marks": len(c.marks_s), "marks_logged": int(rs.events.marks_s.size),
                             "edges": sum(1 for e in c.edges if e.get("used")),
                             "flashes_s": list(c.flashes_s), "warnings": list(c.warnings)})
        return rows


def _nominal_period(session: Session, camera: str) -> float:
    rate = session.manifest.rig.camera(camera).frame_rate or session.manifest.rig.frame_rate
    if abs(rate - 29.97) < 0.01:
        return 1001.0 / 30000.0   # NTSC 29.97 is 30000/1001 exactly
    if abs(rate - 59.94) < 0.01:
        return 1001.0 / 60000.0
    if abs(rate - 23.976) < 0.01:
        return 1001.0 / 24000.0
    return 1.0 / float(rate)


def sync_session(ctx, session: Session, recordings: list[str] | None = None, *, workers: int = 2) -> SyncRun:
    """Synchronise ``recordings`` (default: every filmed recording) of ``session``; store them.

    ``ctx`` is a :class:`studio.engine.jobs.JobContext` (or None): progress per decoded frame,
    cancel between frames. Raises :class:`SyncInputError` when the session has no rig log or a
    recording name is unknown; per-camera problems become statuses and warnings.
    """
    t0 = time.perf_counter()
    if session.manifest.rig_log is None:
        raise SyncInputError(f"session {session.root} has no rig log: strobe synchronisation reads the "
                             "flash times the rig controller logged (STROBE ON/OFF)")
    try:
        events = recording_events(session.rig_log())
    except (OSError, ValueError, KeyError) as exc:
        raise SyncInputError(f"the rig log of {session.root} cannot be read ({exc})") from None
    videos = recording_videos(session)
    names = list(videos) if not recordings else list(recordings)
    unknown = [n for n in names if n not in videos]
    if unknown:
        raise SyncInputError(f"no recording named {', '.join(map(repr, unknown))} in {session.root} "
                             f"(recordings: {', '.join(videos)})")
    jobs = [(rec, cam) for rec in names for cam in videos[rec]]
    tones: dict[str, CameraTone] = {c: camera_tone(session, c) for c in {cam for _, cam in jobs}}
    profiles: dict[tuple[str, str], RowProfiles] = {}
    errors: dict[tuple[str, str], str] = {}
    done = {job: 0.0 for job in jobs}
    lock = threading.Lock()
    stop = threading.Event()

    def decode(job):
        rec, cam = job

        def prog(f):
            with lock:
                done[job] = f
            if stop.is_set():
                raise _Stop()

        return row_profiles(session.path(videos[rec][cam]), tones[cam], recording=rec, camera=cam, progress=prog)

    pool = ThreadPoolExecutor(max_workers=max(1, workers), thread_name_prefix="sync-decode")
    try:
        futures = {pool.submit(decode, job): job for job in jobs}
        pending = set(futures)
        while pending:
            finished, pending = wait(pending, timeout=0.1)
            for fut in finished:
                job = futures[fut]
                try:
                    profiles[job] = fut.result()
                except _Stop:
                    pass
                except SyncInputError as exc:
                    errors[job] = str(exc)
                done[job] = 1.0
            if ctx is not None:
                with lock:
                    frac = sum(done.values()) / max(len(done), 1)
                try:
                    ctx.progress(0.9 * frac, f"decoding {sum(1 for v in done.values() if v >= 1)}/{len(jobs)} videos")
                except BaseException:
                    stop.set()
                    raise
    finally:
        stop.set()
        pool.shutdown(wait=True, cancel_futures=True)

    # fit per camera, jointly over the recordings
    out = SyncRun(session)
    results: dict[str, RecordingSync] = {n: RecordingSync(n, events.get(n) or RecordingEvents(n, None, None, 0.0, None))
                                         for n in names}
    cameras = sorted({cam for _, cam in jobs}, key=lambda c: [x.id for x in session.manifest.rig.cameras].index(c))
    for i, cam in enumerate(cameras):
        if ctx is not None:
            ctx.progress(0.9 + 0.1 * i / max(len(cameras), 1), f"fitting {cam}")
        _sync_camera(session, cam, names, videos, events, profiles, errors, tones[cam], results)
    created = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
    for n, rs in results.items():
        rs.created = created
        rs.provenance = {"studio": __version__, "step": "sync", "rig_log": session.manifest.rig_log}
        _keep_previous(session, rs)
        save_recording_sync(session, rs, {cam: profiles[(n, cam)].rows for cam in rs.cameras if (n, cam) in profiles})
        out.recordings[n] = rs
    out.seconds = time.perf_counter() - t0
    if ctx is not None:
        ctx.progress(1.0, "synchronised")
    return out


class _Stop(Exception):
    """Internal: a decode stopped because the run was cancelled."""


def _stored_edges(session: Session, recording: str, camera: str) -> list[Edge] | None:
    try:
        rs = load_recording_sync(session, recording)
    except (SyncNotFoundError, SyncStoreError):
        return None
    c = rs.cameras.get(camera)
    if c is None or not c.edges:
        return None
    return [Edge.from_dict(e) for e in c.edges]


def _sync_camera(session, cam, names, videos, events, profiles, errors, tone, results) -> None:
    nominal = _nominal_period(session, cam)
    mine = [n for n in names if cam in videos[n]]
    scans: dict[str, EdgeScan] = {}
    rows = None
    for n in mine:
        p = profiles.get((n, cam))
        if p is None:
            continue
        rows = p.height
        ev = events.get(n)
        width = ev.width_s if ev is not None and ev.width_s > 0 else 0.002
        w0 = width / (READOUT_GUESS * nominal / max(p.height - 1, 1))
        scans[n] = scan_edges(p, w0)
    # edges of this camera's other recordings, stored by earlier runs, steady its period and
    # readout (they are the camera's, whichever recording shows them)
    extra: dict[str, list[Edge]] = {}
    for n in videos:
        if n in mine or cam not in videos[n] or n not in events:
            continue
        stored = _stored_edges(session, n, cam)
        if stored:
            extra[n] = stored
    fitted: CameraFit | None = None
    if rows is not None:
        edges = {n: s.edges for n, s in scans.items() if n in events}
        patterns = {n: s.fraction for n, s in scans.items()}
        fitted = fit_camera(cam, rows, {**edges, **extra}, events, nominal, patterns=patterns)
        if np.isfinite(fitted.readout_s) and fitted.readout_s > 0:
            width = np.median([events[n].width_s for n in edges if events[n].width_s > 0] or [0.002])
            w = float(width / fitted.row_time)
            edges = {n: refit_edges(profiles[(n, cam)], s, w) for n, s in scans.items() if n in events}
            fitted = fit_camera(cam, rows, {**edges, **extra}, events, nominal, width_rows=w, patterns=patterns)
    for n in mine:
        results[n].cameras[cam] = _camera_sync(cam, n, events.get(n), profiles.get((n, cam)), scans.get(n),
                                               fitted, errors.get((n, cam)), tone)


def _where(label: int) -> str:
    return f"flash {label}" if label >= 0 else f"sync mark {-label}"


def _camera_sync(cam: str, rec: str, ev: RecordingEvents | None, prof: RowProfiles | None, scan: EdgeScan | None,
                 fitted: CameraFit | None, error: str | None, tone: CameraTone) -> CameraSync:
    who = f"recording {rec!r}, camera {cam}"
    c = CameraSync(cam, "failed", tone=tone.source)
    if tone.warning:
        c.warnings.append(f"{who}: " + tone.warning.split(": ", 1)[-1])
        c.flags["nominal_tone"] = True
    if error is not None or prof is None:
        c.flags["error"] = error or "not decoded"
        c.warnings.append(error or f"{who}: the video was not decoded")
        return c
    c.rows, c.frames = prof.height, prof.frames
    c.classes = scan.classes if scan is not None else ""
    if prof.decode_error:
        c.flags["decode_error"] = prof.decode_error
        c.warnings.append(f"{who}: the video is damaged, {prof.decode_error}; the frames before are used")
    if ev is None or not ev.has_strobe:
        c.status = "no-strobe"
        c.flags["no_strobe"] = True
        c.warnings.append(f"{who}: the rig log has no strobe flash in this recording (was the strobe off?): "
                          "it cannot be synchronised; re-shoot it with the strobe on")
        return c
    if scan is None or scan.status != "ok":
        c.status = "no-flashes"
        what = "every frame is dark" if scan is None or scan.status == "dark" else \
            "every frame is lit alike, with no dark frames around the flashes"
        c.flags["no_flashes"] = scan.status if scan is not None else "dark"
        c.warnings.append(f"{who}: no flash edge in the video ({what}, mean linear level "
                          f"{scan.level if scan else 0:.3f}) although the rig log has {ev.flashes_s.size} flashes "
                          f"and {ev.marks_s.size} sync marks: check that the camera saw the lit scene and that the "
                          "recording starts and ends dark")
        return c
    rf: RecordingFit | None = fitted.recordings.get(rec) if fitted is not None else None
    if fitted is None or rf is None or not rf.ok or not np.isfinite(fitted.frame_period_s):
        c.status = "unmatched"
        c.flags["unmatched_edges"] = len(scan.edges)
        c.warnings.append(f"{who}: {len(scan.edges)} edge(s) found but none matches the rig log's flashes: "
                          "is this video from another recording?")
        c.edges = [e.to_dict() | {"label": None, "used": False} for e in scan.edges]
        return c
    c.status = "synced"
    c.start_s, c.start_sigma_s = rf.start_s, rf.start_sigma_s
    c.frame_period_s, c.frame_period_sigma_s = fitted.frame_period_s, fitted.frame_period_sigma_s
    c.readout_s, c.readout_sigma_s = fitted.readout_s, fitted.readout_sigma_s
    c.step_bias_s = rf.step_bias_s
    c.edges = [m.edge.to_dict() | {"label": m.label, "drop": m.drop, "residual_us": m.residual_s * 1e6,
                                   "sigma_us": m.sigma_s * 1e6, "used": m.used} for m in rf.matches]
    c.edges += [e.to_dict() | {"label": None, "used": False} for e in rf.unmatched]
    for note in fitted.notes:
        c.warnings.append(f"{who}: {note}")
    c.drops = [_locate_drop(Drop(after, count, before), prof.pts_s) for after, count, before in rf.drops]
    clock = c.clock()
    checks = check_recording(clock, ev, scan, c.uncertain_frames())
    c.pulses = [{"label": p.label, "time_s": p.time_s, "status": p.status, "frames": p.frames, "lit": p.lit,
                 "split_row": p.split_row} for p in checks.pulses]
    c.flashes = [p.label for p in checks.pulses if p.label >= 0 and p.status == "seen"]
    c.flashes_s = [p.time_s for p in checks.pulses if p.label >= 0 and p.status == "seen"]
    c.marks_s = [p.time_s for p in checks.pulses if p.label < 0 and p.status == "seen"]
    _flag(c, who, checks, ev, rf, fitted, clock)
    return c


def _locate_drop(d: Drop, pts: np.ndarray) -> Drop:
    """Pin a drop to the frame where the file's timestamps jump, when they do."""
    if d.uncertain is None or pts.size < 3:
        return d
    step = np.diff(pts)
    med = float(np.median(step))
    lo, hi = d.before + 1, d.after
    for i in range(max(lo, 1), min(hi, pts.size - 1) + 1):
        if step[i - 1] > 1.5 * med:
            return Drop(i, d.count, i - 1)
    return d


def _flag(c: CameraSync, who: str, checks, ev: RecordingEvents, rf: RecordingFit, fitted: CameraFit,
          clock: FrameClock) -> None:
    pulses = checks.pulses
    if not pulses:
        return
    mid = 0.5 * (pulses[0].time_s + pulses[-1].time_s)
    gone = [p for p in pulses if p.status in ("not recorded", "partial")]
    late = [p.label for p in gone if p.time_s < mid]
    early = [p.label for p in gone if p.time_s >= mid]
    if late:
        c.flags["late_start"] = late
        nf = sum(1 for x in late if x >= 0)
        c.warnings.append(f"{who}: the camera started late: it missed {', '.join(_where(x) for x in late)}"
                          + (f" ({nf} strobe flash(es) lost)" if nf else ""))
    if early:
        c.flags["early_stop"] = early
        nf = sum(1 for x in early if x >= 0)
        c.warnings.append(f"{who}: the camera stopped early: it missed {', '.join(_where(x) for x in early)}"
                          + (f" ({nf} strobe flash(es) lost)" if nf else ""))
    missing = [p.label for p in pulses if p.status in ("missing", "faint")]
    if missing:
        c.flags["missing"] = missing
        c.warnings.append(f"{who}: {', '.join(_where(x) for x in missing)} of the rig log did not light the "
                          "frames where it fell (a missed flash: the LEDs did not fire, or the view was covered)")
    uncertain = [p.label for p in pulses if p.status == "uncertain"]
    if c.drops:
        c.flags["dropped_frames"] = [{"after": d.after, "count": d.count, "before": d.before} for d in c.drops]
        for d in c.drops:
            where = (f"before file frame {d.after}" if d.uncertain is None else
                     f"between file frames {d.before} and {d.after}")
            kind = "dropped" if d.count > 0 else "repeated"
            c.warnings.append(f"{who}: the camera {kind} {abs(d.count)} frame(s) {where} (the edges after it "
                              f"are {abs(d.count)} period(s) off)"
                              + (f"; {len(uncertain)} flash(es) in between cannot be placed and are left out"
                                 if uncertain else ""))
    if checks.unexplained_frames:
        c.flags["unexplained_frames"] = checks.unexplained_frames
        c.warnings.append(f"{who}: frame(s) {_ranges(checks.unexplained_frames)} hold light no flash of the rig "
                          "log explains (an extra or duplicated flash, or a lamp)")
    if checks.doubled_frames:
        c.flags["doubled_frames"] = checks.doubled_frames
        c.warnings.append(f"{who}: frame(s) {_ranges(checks.doubled_frames)} hold about twice a flash's light "
                          "(a duplicated flash)")
    unmatched = [e for e in rf.unmatched if e.kind == "pair" and e.sigma < 0.5]
    if unmatched:
        c.flags["unmatched_edges"] = len(unmatched)
        c.warnings.append(f"{who}: {len(unmatched)} sharp flash edge(s) match no pulse of the rig log "
                          f"(frames {_ranges(sorted({e.frame for e in unmatched}))})")
    rejected = [m for m in rf.matches if not m.used]
    if rejected:
        c.flags["outlier_edges"] = len(rejected)


def _ranges(xs: list[int]) -> str:
    xs = sorted(set(int(x) for x in xs))
    out, i = [], 0
    while i < len(xs):
        j = i
        while j + 1 < len(xs) and xs[j + 1] == xs[j] + 1:
            j += 1
        out.append(f"{xs[i]}" if i == j else f"{xs[i]}–{xs[j]}")
        i = j + 1
    return ", ".join(out)


def _keep_previous(session: Session, rs: RecordingSync) -> None:
    """A camera that failed now keeps the fit stored before (with a warning), so nothing synchronised
    earlier is lost to a damaged copy or a missing file."""
    failed = [cam for cam, c in rs.cameras.items() if c.status == "failed"]
    if not failed:
        return
    try:
        old = load_recording_sync(session, rs.recording)
    except (SyncNotFoundError, SyncStoreError):
        return
    for cam in failed:
        prev = old.cameras.get(cam)
        if prev is not None and prev.synced:
            why = rs.cameras[cam].warnings[-1] if rs.cameras[cam].warnings else "it failed"
            prev.warnings = [w for w in prev.warnings if not w.startswith("kept from")] + \
                [f"kept from the run of {old.created}: this run could not sync it ({why})"]
            prev.flags["kept_previous"] = old.created
            rs.cameras[cam] = prev
