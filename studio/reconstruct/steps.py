"""The reconstruction of a take as an engine step: flash after flash, a PLY per flash, a summary.

``reconstruct_take(ctx, source, take, out_dir, flashes=None)`` is a plain engine job
(:mod:`studio.engine.jobs`): it reports progress per pair and per flash, stops at the next pair
when cancel is asked (the flashes already written stay; none is half-written: PLYs are written
atomically), and returns a JSON-safe summary — per flash: points per pair, triangles, per-pair
agreement, seconds and problems — of the flashes it ran. ``summary.json`` holds every flash ever
reconstructed of the take: after each flash the file is re-read and that flash's entry merged in
(replacing an earlier run's entry of the same flash), under a lock and written atomically, so a
``--flashes 10:20`` run after a ``--flashes 0:10`` run keeps both, and a cancelled run keeps the
entries of the flashes it finished (:func:`merge_summary`).

Files: ``<out_dir>/<take>/flash-NNNN.ply`` (the mesh) and ``flash-NNNN-cloud.ply`` (the pairs'
dual-colour clouds it was made of), :mod:`studio.reconstruct.ply`.

In a session, :func:`reconstruct_session` reads the session's own calibration and
synchronisation (:class:`~studio.reconstruct.sources.SessionSource`), writes under
``reconstruction/`` and records each flash's mesh as a manifest artifact as soon as it is written
(:mod:`studio.reconstruct.artifacts`: names, kinds, paths; params take, flash, triangles,
points, agreement) and the take's summary last: a cancelled run keeps the flashes done.
"""

from __future__ import annotations

import json
import threading
import time
from contextlib import contextmanager
from pathlib import Path

from studio.reconstruct.artifacts import CLOUD_KIND, FOLDER, MESH_KIND, SUMMARY_KIND, cloud_path, flash_path
from studio.reconstruct.pipeline import ReconstructParams, Reconstructor
from studio.reconstruct.ply import write_cloud_ply, write_flash_ply
from studio.reconstruct.sources import FlashSource
from studio.session.atomic import write_json_atomic

__all__ = ["reconstruct_take", "reconstruct_session", "merge_summary", "flash_path", "cloud_path",
           "parse_flash_range", "flash_parts", "part_summary_path", "reconstruct_part", "assemble_take",
           "params_from_dict", "FOLDER", "MESH_KIND", "CLOUD_KIND", "SUMMARY_KIND"]

_LOCAL = threading.Lock()


@contextmanager
def _process_lock():
    """Outside a session: the threads of this process only (a session uses its writer's lock)."""
    with _LOCAL:
        yield


def merge_summary(path: str | Path, run: dict, lock=_process_lock) -> dict:
    """Merge ``run`` (a take's summary: ``take``, ``flashes`` entries with a ``flash`` index, and the
    run's own fields) into the take's ``summary.json`` at ``path`` and write it atomically.

    Under ``lock()`` (a context manager; in a session its writer's lock,
    :func:`studio.session.writer.session_lock`): the file is re-read, entries of flashes not in
    ``run`` kept, those in it replaced, all sorted by flash; the other fields are ``run``'s (the
    latest run's voxel, thresholds, problems, seconds). A file that is not a summary of this take
    (damaged, another take) is kept beside it as ``summary.json.unreadable`` and named in the
    ``problems`` (``run``'s too). Returns what was written."""
    path = Path(path)
    with lock():
        kept: dict[int, dict] = {}
        problems: list[str] = []
        if path.exists():
            try:
                old = json.loads(path.read_text(encoding="utf-8"))
                if not isinstance(old, dict) or old.get("take") != run["take"]:
                    raise ValueError(f"not a summary of take {run['take']!r}")
                kept = {int(e["flash"]): e for e in old.get("flashes", [])}
            except (OSError, UnicodeDecodeError, ValueError, KeyError, TypeError) as exc:
                aside = path.with_name(path.name + ".unreadable")
                path.replace(aside)
                problems.append(f"{path}: unreadable ({exc}); kept as {aside.name}, the summary starts again")
        for e in run["flashes"]:
            kept[int(e["flash"])] = e
        run.setdefault("problems", []).extend(problems)   # said again by the run's later merges
        merged = dict(run) | {"flashes": [kept[f] for f in sorted(kept)]}
        path.parent.mkdir(parents=True, exist_ok=True)
        write_json_atomic(path, merged)
        return merged



def parse_flash_range(text: str | None, available: list[int]) -> list[int]:
    """Flashes selected by ``A:B`` (B excluded, either side optional), ``N`` or ``A,B,C`` among
    ``available``; raises ValueError naming what is wrong."""
    if text is None or text == "":
        return list(available)
    text = text.strip()
    try:
        if ":" in text:
            a, b = text.split(":", 1)
            lo = int(a) if a else min(available, default=0)
            hi = int(b) if b else max(available, default=-1) + 1
            chosen = [f for f in available if lo <= f < hi]
        else:
            wanted = [int(x) for x in text.split(",")]
            missing = [f for f in wanted if f not in available]
            if missing:
                raise ValueError(f"flash(es) {missing} not available (the take has {available[0]}–{available[-1]})"
                                 if available else "the take has no flash recorded by every camera")
            chosen = wanted
    except ValueError as exc:
        if "not available" in str(exc) or "no flash" in str(exc):
            raise
        raise ValueError(f"flashes must look like A:B, N or A,B,C — got {text!r}") from None
    if not chosen:
        raise ValueError(f"no flash of {text!r} is available (the take has {len(available)} flashes)")
    return chosen


def flash_parts(flashes: list[int], run: int) -> list[tuple[int, int]]:
    """The parts ``[lo, hi)`` a take's ``flashes`` are cut into: runs of ``run`` flash numbers
    (0–7, 8–15, … for 8) holding at least one of them. The temporal prior restarts at each part
    (``reconstruct_take(restart_every=run)``), so a part gives the same meshes whoever runs it,
    alone or in a whole take."""
    if run < 1:
        raise ValueError(f"a part must hold at least one flash (got {run})")
    starts = sorted({f - f % run for f in flashes})
    return [(a, a + run) for a in starts]


def part_summary_path(out_dir: str | Path, take: str, part: tuple[int, int]) -> Path:
    """``<out_dir>/<take>/parts/flash-AAAA-BBBB.json``: a part's summary (B excluded)."""
    return Path(out_dir) / take / "parts" / f"flash-{part[0]:04d}-{part[1]:04d}.json"


def reconstruct_take(ctx, source: FlashSource, take: str, out_dir: str | Path, flashes: list[int] | None = None,
                     params: ReconstructParams | None = None, on_flash=None, lock=_process_lock, *,
                     restart_every: int | None = None, summary_path: str | Path | None = None) -> dict:
    """Reconstruct ``flashes`` (default: all) of ``take`` into ``out_dir`` (see the module docstring).

    ``on_flash(entry)`` (optional) is called on the worker thread after each flash's files are
    written, with its summary entry (``path`` and ``cloud`` the files, or None). ``restart_every``
    (optional): the temporal prior also restarts at every flash number divisible by it (the
    parts of :func:`flash_parts`). Each flash is merged into the summary at ``summary_path``
    (default ``<out_dir>/<take>/summary.json``) under ``lock`` (:func:`merge_summary`). Returns this
    run's summary; its ``summary_flashes`` counts the flashes the merged file holds."""
    t0 = time.perf_counter()
    available = source.flashes(take)
    chosen = list(available) if flashes is None else [f for f in flashes if f in available]
    if not chosen:
        raise ValueError(f"take {take!r}: no flash to reconstruct (available: {len(available)})")
    target = Path(summary_path) if summary_path else Path(out_dir) / take / "summary.json"
    rc = Reconstructor(source, params)
    n_pairs = len(rc.pairs)
    written: list[dict] = []
    summary = {"take": take, "flashes": written, "voxel_mm": rc.voxel, "problems": list(rc.camera_problems),
               "agreement_thresholds": [t.to_dict() for t in rc.tolerances.values()]}
    for i, f in enumerate(chosen):
        done_pairs = [0]

        def tick():
            if ctx is not None:
                ctx.progress((i + done_pairs[0] / (n_pairs + 1)) / len(chosen),
                             f"{take}: flash {f} ({i + 1}/{len(chosen)}), pair {min(done_pairs[0] + 1, n_pairs)}/{n_pairs}")
            done_pairs[0] += 1

        if i > 0 and (chosen[i - 1] != f - 1 or (restart_every and f % restart_every == 0)):
            rc.reset()  # a gap (the previous flash is no prior), or the start of a part
        res = rc.flash(take, f, cancel=tick)
        path = flash_path(out_dir, take, f)
        path.parent.mkdir(parents=True, exist_ok=True)
        cloud = res.cloud()
        if res.mesh.n_faces:
            write_flash_ply(path, res.mesh)
        if len(cloud):
            write_cloud_ply(cloud_path(out_dir, take, f), cloud, take=take, flash=f,
                            meta={"pairs": sorted(int(k) for k in res.pairs)})
        entry = res.summary() | {"path": str(path) if res.mesh.n_faces else None,
                                 "cloud": str(cloud_path(out_dir, take, f)) if len(cloud) else None}
        written.append(entry)
        summary["seconds"] = time.perf_counter() - t0
        n_merged = len(merge_summary(target, summary, lock)["flashes"])
        if on_flash is not None:
            on_flash(entry)
    summary["summary_flashes"] = n_merged
    if ctx is not None:
        ctx.progress(1.0, f"{take}: {len(written)} flashes reconstructed")
    return summary


def reconstruct_session(ctx, session, take: str, flashes: list[int] | None = None,
                        params: ReconstructParams | None = None) -> dict:
    """Engine step: reconstruct ``flashes`` (default: all) of a session's ``take`` from its own
    calibration and synchronisation, recording the artifacts (module docstring). ``session`` a
    :class:`studio.session.Session` or its folder. Returns the take's summary (``session`` added)."""
    from studio.reconstruct.sources import SessionSource
    from studio.session import Session

    s = session if isinstance(session, Session) else Session.open(session, check_files=False)
    source = SessionSource(s)
    out_dir = s.path(FOLDER)

    def record(entry: dict) -> None:
        for a in _flash_artifacts(s, take, entry):
            s.add_artifact(a)

    from studio.session.writer import session_lock

    try:
        summary = reconstruct_take(ctx, source, take, out_dir, flashes, params, on_flash=record,
                                   lock=lambda: session_lock(s.root))
    finally:
        source.close()
    summary["session"] = str(s.root)
    summary["warnings"] = list(source.warnings)
    every = json.loads((Path(out_dir) / take / "summary.json").read_text(encoding="utf-8"))["flashes"]
    s.add_artifact(_summary_artifact(s, take, every))   # this run's flashes merged with earlier runs'
    return summary


def _rel(s, path: str | Path) -> str:
    return Path(path).resolve().relative_to(Path(s.root).resolve()).as_posix()


def _flash_artifacts(s, take: str, entry: dict) -> list:
    """The manifest artifacts of one flash's summary entry (its mesh and its cloud, when written)."""
    from studio.session import Artifact

    f = int(entry["flash"])
    common = {"take": take, "flash": f}
    out = []
    if entry["path"]:
        out.append(Artifact(f"mesh-{take}-{f:04d}", MESH_KIND, _rel(s, entry["path"]), step="reconstruct",
                            params=common | {"triangles": entry["triangles"], "vertices": entry["vertices"],
                                             "points": entry["points"], "agreement_mm": entry["agreement_mm"],
                                             "problems": len(entry["problems"])}))
    if entry["cloud"]:
        out.append(Artifact(f"cloud-{take}-{f:04d}", CLOUD_KIND, _rel(s, entry["cloud"]), step="reconstruct",
                            params=common | {"points": entry["points"]}))
    return out


def _summary_artifact(s, take: str, flashes: list[dict]):
    """The take's summary artifact, counting ``flashes`` (every entry its ``summary.json`` holds)."""
    from studio.session import Artifact

    return Artifact(f"reconstruction-{take}", SUMMARY_KIND, _rel(s, Path(s.path(FOLDER)) / take / "summary.json"),
                    step="reconstruct",
                    params={"take": take, "flashes": len(flashes),
                            "triangles": sum(e["triangles"] for e in flashes),
                            "problems": sum(len(e["problems"]) for e in flashes)})


# -- a take in parts (the pipeline's tasks: studio.app.pipeline_steps) ---------------------------------------
def reconstruct_part(ctx, session_root: str, take: str, part: list[int], flashes: list[int],
                     params: dict | None = None) -> dict:
    """Task: reconstruct ``flashes`` (those of part ``[lo, hi)`` to do) of ``take`` from the session
    at ``session_root`` (on shared storage: this runs on a farm's worker as well), writing their PLYs
    and the part's summary (:func:`part_summary_path`) atomically; nothing is recorded in the manifest
    (the client does that when the take is whole: :func:`assemble_take`). ``params``: a
    :class:`ReconstructParams` as a dict (``dataclasses.asdict``), default the defaults.
    Returns a small dict: flashes, triangles, seconds."""
    from studio.reconstruct.sources import SessionSource

    lo, hi = int(part[0]), int(part[1])
    rp = params_from_dict(params) if params else ReconstructParams()
    source = SessionSource(session_root)
    try:
        out_dir = source.session.path(FOLDER)
        summary = reconstruct_take(ctx, source, take, out_dir, [int(f) for f in flashes], rp, restart_every=hi - lo,
                                   summary_path=part_summary_path(out_dir, take, (lo, hi)))
    finally:
        source.close()
    return {"flashes": len(summary["flashes"]), "triangles": sum(e["triangles"] for e in summary["flashes"]),
            "seconds": round(summary["seconds"], 3)}


def assemble_take(session, take: str, parts: list[tuple[int, int]], warnings: list[str] = ()) -> dict:
    """Client side: the parts' summaries of ``take`` made into its ``summary.json``, and every
    flash's mesh and cloud and the take's summary recorded in the manifest in one write. Raises
    FileNotFoundError naming a part whose summary is missing (``studio run`` redoes it)."""
    import json

    from studio.session import Session

    s = session if isinstance(session, Session) else Session.open(session, check_files=False)
    out_dir = s.path(FOLDER)
    flashes, problems, voxel, seconds = [], [], None, 0.0
    for part in parts:
        path = part_summary_path(out_dir, take, part)
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise FileNotFoundError(f"take {take!r}: flashes {part[0]}–{part[1] - 1} have no summary ({path}); "
                                    f"run: studio run {s.root} --take {take}") from None
        flashes += data["flashes"]
        problems += [p for p in data.get("problems", []) if p not in problems]
        voxel = data.get("voxel_mm", voxel)
        seconds += float(data.get("seconds", 0.0))
    flashes.sort(key=lambda e: int(e["flash"]))
    summary = {"take": take, "flashes": flashes, "voxel_mm": voxel, "problems": problems, "seconds": seconds,
               "parts": [list(p) for p in parts], "session": str(s.root), "warnings": list(warnings)}
    from studio.session.writer import session_lock

    # merged like a local run's flashes: a run of some parts (--flashes) keeps the others' entries
    merged = merge_summary(Path(out_dir) / take / "summary.json", summary, lambda: session_lock(s.root))
    new = [a for e in flashes for a in _flash_artifacts(s, take, e)] + [_summary_artifact(s, take, merged["flashes"])]
    missing = [a.path for a in new if not s.path(a.path).exists()]
    if missing:
        raise FileNotFoundError(f"take {take!r}: {len(missing)} reconstruction files are missing ({missing[0]}, …); "
                                f"run: studio run {s.root} --take {take}")
    import datetime as _dt

    now = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
    names = {a.name for a in new}
    for a in new:
        a.created = a.created or now

    def put(m) -> None:
        m.artifacts = [a for a in m.artifacts if a.name not in names] + new

    s.update(put)
    return summary


def params_from_dict(d: dict) -> ReconstructParams:
    """A :class:`ReconstructParams` from its ``dataclasses.asdict`` (what travels in a task)."""
    from studio.reconstruct.stereo import StereoParams

    d = dict(d)
    return ReconstructParams(**(d | {"stereo": StereoParams(**d.get("stereo", {}))}))
