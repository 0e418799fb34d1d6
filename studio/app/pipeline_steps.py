"""The processing steps of :mod:`studio.app.pipeline`, in dependency order, as they exist today.

    calibrate radiometric (per camera)  →  sync (per recording)  →  calibrate geometric (per camera)
                                                             →  reconstruct (per take)
                                                             →  perfcap (per take)

The radiometric calibration comes first because the synchronisation linearises every frame
through the camera's calibrated tone curve (:mod:`studio.sync.tone`); the geometric calibration
reads the board sweeps as assembled flashes (so after sync); the reconstruction reads a take's
flashes with the calibrated geometry; performance capture (the reference mesh tracked through every take,
two textures and the chromophore maps per flash, OBJ/USD) reads the meshes. Each node's ``inputs`` are every
file its step reads for the subject, so a re-filmed chart or an edited rig log re-runs exactly what
depends on it; its ``version`` changes when the step's code changes what it writes.
"""

from __future__ import annotations

from studio.app.executor import Task
from studio.app.pipeline import Node, register_node
from studio.session.session import Session

__all__ = ["RADIOMETRIC", "SYNC", "GEOMETRIC", "RECONSTRUCT", "PERFCAP", "PART_FLASHES"]

#: a take is reconstructed in parts of this many flash numbers (0–7, 8–15, …), one task each; the
#: temporal prior restarts at each part, so a part's meshes do not depend on who ran it (a farm's
#: unit of work: ≈ 8 × the time of one flash)
PART_FLASHES = 8


# -- radiometric calibration, per camera --------------------------------------------------------------
def _radiometric_subjects(session: Session) -> list[str]:
    filmed = {cam for c in session.manifest.calibration.charts for cam in c.videos}
    return [c.id for c in session.manifest.rig.cameras if c.id in filmed]


def _radiometric_inputs(session: Session, camera: str) -> list[str]:
    from studio.calibration.store import FOLDER

    cal = session.manifest.calibration
    files = [v.path for c in cal.charts for cam, v in c.videos.items() if cam == camera]
    files += [im.path for ms in cal.multispectral for im in ms.images]
    files += [ms.calibration for ms in cal.multispectral if ms.calibration]
    return files + [f"{FOLDER}/corners.json"]   # the corners a supervisor clicked


def _radiometric_outputs(session: Session, camera: str) -> list[str]:
    from studio.calibration.store import calibration_path

    return [calibration_path(camera)]


def _radiometric_params(session: Session) -> dict:
    """The options and the rig (cameras, filters, lights): the manifest file itself changes with
    every artifact any step records, so the parts the calibration reads are keyed instead."""
    import dataclasses

    from studio.calibration.pipeline import CalibrationOptions
    from studio.calibration.store import load_thresholds

    return {"options": CalibrationOptions(thresholds=load_thresholds(session)).to_dict(),
            "rig": dataclasses.asdict(session.manifest.rig)}


def _radiometric_run(ctx, session: Session, cameras: list[str]) -> dict[str, str]:
    from studio.calibration.errors import CalibrationInputError
    from studio.calibration.pipeline import CalibrationOptions, calibrate_session
    from studio.calibration.store import load_thresholds

    try:
        out = calibrate_session(ctx, session, cameras, CalibrationOptions(thresholds=load_thresholds(session)))
    except CalibrationInputError as exc:   # common to every camera (no multispectral capture, say)
        return {c: str(exc) for c in cameras}
    return dict(out.errors)


RADIOMETRIC = register_node(Node(
    "calibrate radiometric", "Radiometric calibration", "camera", "1",
    _radiometric_subjects, _radiometric_inputs, _radiometric_outputs, _radiometric_run, _radiometric_params))


# -- strobe synchronisation, per recording ------------------------------------------------------------
def _sync_subjects(session: Session) -> list[str]:
    from studio.sync.events import recording_videos

    return list(recording_videos(session)) if session.manifest.rig_log else []


def _sync_inputs(session: Session, recording: str) -> list[str]:
    from studio.calibration.store import calibration_path
    from studio.sync.events import recording_videos

    videos = recording_videos(session).get(recording, {})
    return (list(videos.values()) + [session.manifest.rig_log]
            + [calibration_path(c) for c in videos])   # the tone curves frames are linearised through


def _sync_outputs(session: Session, recording: str) -> list[str]:
    from studio.sync.store import sync_path

    return [sync_path(recording)]


def _sync_run(ctx, session: Session, recordings: list[str]) -> dict[str, str]:
    from studio.sync.errors import SyncInputError
    from studio.sync.pipeline import sync_session

    try:
        out = sync_session(ctx, session, recordings)
    except SyncInputError as exc:
        return {r: str(exc) for r in recordings}
    failures = {}
    for name in recordings:
        rs = out.recordings.get(name)
        if rs is None:
            failures[name] = "not synchronised"
        elif not any(c.status == "synced" for c in rs.cameras.values()):
            failures[name] = "; ".join(w for c in rs.cameras.values() for w in c.warnings) or "no camera synced"
    return failures


SYNC = register_node(Node(
    "sync", "Strobe synchronisation", "recording", "1",
    _sync_subjects, _sync_inputs, _sync_outputs, _sync_run, after=("calibrate radiometric",)))
# one task for all recordings: a camera's clock is fitted jointly over every recording it filmed
# (studio.sync.pipeline), so recordings synchronised apart would depend on which finished first


# -- geometric calibration, per camera (one joint solve over the rig) -------------------------------------
def _board_recordings(session: Session) -> dict[str, dict[str, str]]:
    from studio.sync.events import recording_videos

    return {r: v for r, v in recording_videos(session).items() if r.startswith("calibration-board")}


def _geometric_subjects(session: Session) -> list[str]:
    filmed = {cam for videos in _board_recordings(session).values() for cam in videos}
    return [c.id for c in session.manifest.rig.cameras if c.id in filmed]


def _geometric_inputs(session: Session, camera: str) -> list[str]:
    """Every board recording of every camera, and their syncs: the rig is solved jointly, so
    any camera's board footage moves every camera's pose."""
    from studio.sync.store import sync_path

    boards = _board_recordings(session)
    return [p for videos in boards.values() for p in videos.values()] + [sync_path(r) for r in boards]


def _geometric_outputs(session: Session, camera: str) -> list[str]:
    from studio.calibration.geometric.store import geometry_path

    return [geometry_path(camera)]


def _geometric_params(session: Session) -> dict:
    import dataclasses

    from studio.calibration.geometric.pipeline import GeometricOptions

    return {"options": GeometricOptions().to_dict(), "boards": [dataclasses.asdict(b) for b in session.manifest.calibration.boards]}


def _geometric_run(ctx, session: Session, cameras: list[str]) -> dict[str, str]:
    from studio.calibration.errors import CalibrationInputError
    from studio.calibration.geometric.pipeline import calibrate_session

    try:
        out = calibrate_session(ctx, session, cameras)
    except CalibrationInputError as exc:
        return {c: str(exc) for c in cameras}
    return {c: e for c, e in out.errors.items() if c in cameras}


GEOMETRIC = register_node(Node(
    "calibrate geometric", "Geometric calibration", "camera", "1",
    _geometric_subjects, _geometric_inputs, _geometric_outputs, _geometric_run, _geometric_params,
    after=("sync",)))


# -- reconstruction, per take ------------------------------------------------------------------------------
def _reconstruct_subjects(session: Session) -> list[str]:
    return [t.name for t in session.manifest.takes if t.videos]


def _reconstruct_inputs(session: Session, take: str) -> list[str]:
    from studio.calibration.geometric.store import geometry_path
    from studio.calibration.store import calibration_path
    from studio.sync.store import sync_path

    t = session.manifest.take(take)
    cams = list(t.videos)
    return ([v.path for v in t.videos.values()] + [sync_path(take)]
            + [geometry_path(c) for c in cams] + [calibration_path(c) for c in cams])


def _reconstruct_outputs(session: Session, take: str) -> list[str]:
    from studio.reconstruct.artifacts import FOLDER

    return [f"{FOLDER}/{take}/summary.json"]


def _reconstruct_params(session: Session) -> dict:
    import dataclasses

    from studio.reconstruct.pipeline import ReconstructParams

    return dataclasses.asdict(ReconstructParams()) | {"part_flashes": PART_FLASHES}


def _take_flashes(session: Session, take: str) -> list[int]:
    """The take's flashes every camera recorded whole (from its synchronisation; no decoding)."""
    from studio.sync import FlashReader

    reader = FlashReader(session)
    try:
        if take not in reader.recordings():
            raise FileNotFoundError(f"take {take!r} is not synchronised; run: studio sync {session.root} --recording {take}")
        return reader.flashes(take)
    finally:
        reader.close()


def _reconstruct_split(node: Node, session: Session, takes: list[str], flashes: str | None) -> list[Task]:
    """One task per part of each take (:func:`studio.reconstruct.steps.flash_parts`); with
    ``--flashes``, the parts holding those flashes (whole parts: the prior restarts at each). A
    take whose flashes cannot be listed gets no task: its gather says why."""
    import dataclasses

    from studio.reconstruct.artifacts import FOLDER
    from studio.reconstruct.pipeline import ReconstructParams
    from studio.reconstruct.steps import flash_parts, parse_flash_range, part_summary_path

    params = dataclasses.asdict(ReconstructParams())
    tasks = []
    for take in takes:
        try:
            available = _take_flashes(session, take)
        except (FileNotFoundError, ValueError, KeyError):
            continue
        chosen = parse_flash_range(flashes, available) if flashes is not None else available
        for lo, hi in flash_parts(chosen, PART_FLASHES):
            todo = [f for f in available if lo <= f < hi]
            tasks.append(Task(node.name, take, f"{lo}:{hi}", "studio.reconstruct.steps:reconstruct_part",
                              {"take": take, "part": [lo, hi], "flashes": todo, "params": params},
                              (f"{FOLDER}/{take}/parts/{part_summary_path('', take, (lo, hi)).name}",), len(todo)))
    return tasks


def _reconstruct_gather(ctx, session: Session, take: str) -> str | None:
    """The take's parts made into its summary and manifest artifacts (client side)."""
    from studio.reconstruct.steps import assemble_take, flash_parts

    summary = assemble_take(session, take, flash_parts(_take_flashes(session, take), PART_FLASHES))
    if not any(e["triangles"] for e in summary["flashes"]):
        return "no flash gave a mesh: " + "; ".join([p for e in summary["flashes"] for p in e["problems"]][:3])
    return None


def _reconstruct_run(ctx, session: Session, takes: list[str]) -> dict[str, str]:
    raise RuntimeError("the reconstruction runs as parts (split/gather): studio.app.pipeline.run runs it")


RECONSTRUCT = register_node(Node(
    "reconstruct", "Reconstruction (meshes per flash)", "take", "2",
    _reconstruct_subjects, _reconstruct_inputs, _reconstruct_outputs, _reconstruct_run, _reconstruct_params,
    after=("calibrate geometric",), split=_reconstruct_split, gather=_reconstruct_gather, by_flash=True))


# -- performance capture, per take (tracked meshes, two textures, chromophore maps, exports) --------------
def _perfcap_subjects(session: Session) -> list[str]:
    return _reconstruct_subjects(session)


def _perfcap_inputs(session: Session, take: str) -> list[str]:
    """The take's reconstruction and the reference take's (the reference mesh and maps come from
    it), and what the textures read: the take's footage, sync, geometry and radiometric models."""
    from studio.perfcap.steps import PerfcapParams
    from studio.reconstruct.artifacts import FOLDER

    reference = PerfcapParams().reference_take
    return (sorted({f"{FOLDER}/{take}/summary.json", f"{FOLDER}/{reference}/summary.json"})
            + _reconstruct_inputs(session, take))


def _perfcap_outputs(session: Session, take: str) -> list[str]:
    from studio.perfcap.artifacts import FOLDER

    return [f"{FOLDER}/{take}/summary.json"]


def _perfcap_params(session: Session) -> dict:
    from studio.perfcap.steps import PerfcapParams

    return PerfcapParams().to_dict()


def _perfcap_run(ctx, session: Session, takes: list[str]) -> dict[str, str]:
    from studio.perfcap.steps import PerfcapParams, perfcap_session

    reference = PerfcapParams().reference_take
    takes = sorted(takes, key=lambda t: t != reference)   # the reference take makes the reference mesh
    failures = {}
    for k, take in enumerate(takes):
        try:
            perfcap_session(ctx.subrange(k / len(takes), (k + 1) / len(takes)), session, take)
        except (FileNotFoundError, ValueError, KeyError) as exc:
            failures[take] = str(exc)
    return failures


PERFCAP = register_node(Node(
    "perfcap", "Performance capture (tracked meshes, textures, maps, USD)", "take", "1",
    _perfcap_subjects, _perfcap_inputs, _perfcap_outputs, _perfcap_run, _perfcap_params,
    after=("reconstruct",)))
