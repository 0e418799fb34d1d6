"""A small virtual shoot for the reconstruction and viewer tests, and the steps that make it a
calibrated, synchronised, reconstructed session (the fixtures are in tests/conftest.py).

The tiny preset (320 × 240), one neutral take of 12 frames (the cameras start up to 0.2 s apart:
12 frames leave several flashes that all eight record whole), no calibration captures; seed 5
(the stereo was tuned on the demo session only). Rendering ≈ 20 s on two cores, sync ≈ 5 s.
"""

from __future__ import annotations

import shutil
from dataclasses import replace
from pathlib import Path

TAKE = "neutral"


def render_shoot(out: Path) -> Path:
    from studio.synth.presets import PRESETS
    from studio.synth.synthesize import synthesize

    synthesize(None, out, replace(PRESETS["tiny"], frames=12), expressions=[TAKE], seed=5, calibration=False)
    return out


def write_true_geometry(session, truth, skip=()) -> None:
    """Store the virtual rig's true cameras as the session's geometric calibration (what the
    geometric calibration will write; the tests read truth, the pipeline only the session)."""
    from studio.calibration.geometric import CameraGeometry, save_camera_geometry

    for cid, c in truth.cameras.items():
        if cid in skip:
            continue
        save_camera_geometry(session, CameraGeometry(cid, c.K, c.dist, c.R, c.t, (c.width, c.height), rms_px=0.0,
                                                     provenance={"rig_frame": "virtual rig world",
                                                                 "source": "tests: the virtual rig's truth"}))


def calibrate_copy(shoot: Path, root: Path) -> Path:
    """A copy of ``shoot`` (session and truth) whose session is synchronised (studio sync) and
    carries the true cameras as its geometric calibration: what SessionSource reads."""
    from studio.session import Session
    from studio.sync import sync_session
    from studio.synth.truth import GroundTruth

    shutil.copytree(shoot / "session", root / "session")
    shutil.copytree(shoot / "truth", root / "truth")
    session = Session.open(root / "session")
    sync_session(None, session)
    write_true_geometry(session, GroundTruth(root / "truth"))
    return root


def reconstruct_copy(calibrated: Path, root: Path, flashes: int = 3) -> Path:
    """A copy of a calibrated shoot with its take's first ``flashes`` flashes reconstructed into
    the session (studio reconstruct's step: meshes, clouds, artifacts)."""
    from studio.reconstruct.sources import SessionSource
    from studio.reconstruct.steps import reconstruct_session
    from studio.session import Session
    import warnings

    shutil.copytree(calibrated / "session", root / "session")
    shutil.copytree(calibrated / "truth", root / "truth")
    session = Session.open(root / "session")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)   # nominal tone curves: no radiometric calibration
        src = SessionSource(session)
        chosen = src.flashes(TAKE)[:flashes]
        src.close()
        reconstruct_session(None, session, TAKE, chosen)
    return root


def add_dense_take(session_root: Path, take: str = "dense", flashes: int = 3, n: int = 502,
                   centre=(0.0, -35.0, 67.0)) -> int:
    """Record a take of ``flashes`` synthetic flash meshes of ``2 (n − 1)²`` triangles (502 →
    502,002) with their clouds into a session: a face-sized cap (180 × 240 mm, 40 mm deep, facing
    the rig's cameras at +z) breathing from flash to flash — the viewer's 500k-triangle load.
    Returns the triangle count."""
    import numpy as np

    from studio.reconstruct.artifacts import CLOUD_KIND, MESH_KIND, cloud_path, flash_path
    from studio.reconstruct.cloud import DualColourCloud
    from studio.reconstruct.mesh import FlashMesh, vertex_normals
    from studio.reconstruct.ply import write_cloud_ply, write_flash_ply
    from studio.session import Artifact, Session

    s = Session.open(session_root, check_files=False)
    u, v = np.meshgrid(np.linspace(-1, 1, n), np.linspace(-1, 1, n))
    idx = np.arange(n * n).reshape(n, n)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, 1:].ravel(), idx[1:, :-1].ravel()
    faces = np.concatenate([np.c_[a, b, c], np.c_[a, c, d]]).astype(np.int32)
    rng = np.random.default_rng(0)
    for f in range(flashes):
        depth = 40.0 * (1.0 + 0.03 * f) * np.clip(1 - u ** 2 - v ** 2, 0, None)
        verts = np.c_[centre[0] + 90 * u.ravel(), centre[1] + 120 * v.ravel(), centre[2] + depth.ravel()]
        verts = verts.astype(np.float32)
        clear = np.c_[0.55 + 0.2 * u.ravel(), 0.35 + 0.1 * v.ravel(), 0.3 * np.ones(n * n)].astype(np.float32)
        conf = (0.5 + 0.5 * np.cos(3 * u.ravel()) * np.cos(3 * v.ravel())).astype(np.float32)
        mesh = FlashMesh(verts, faces, vertex_normals(verts, faces), clear, (0.7 * clear).astype(np.float32), conf,
                         np.full(n * n, 2, np.uint8), take, f, {"voxel_mm": 0.5, "pairs": [1, 2, 3, 4]})
        out = s.path("reconstruction")
        write_flash_ply(flash_path(out, take, f), mesh)
        pick = rng.choice(n * n, 200_000, replace=False)
        pair = (1 + (u.ravel()[pick] > 0) + 2 * (v.ravel()[pick] > 0)).astype(np.int16)
        cloud = DualColourCloud(verts[pick], mesh.normals[pick], clear[pick], mesh.filtered[pick], conf[pick], pair,
                                np.zeros((len(pick), 2), np.float32))
        write_cloud_ply(cloud_path(out, take, f), cloud, take=take, flash=f)
        for kind, path, name in ((MESH_KIND, flash_path(out, take, f), "mesh"),
                                 (CLOUD_KIND, cloud_path(out, take, f), "cloud")):
            s.add_artifact(Artifact(f"{name}-{take}-{f:04d}", kind, path.relative_to(s.root).as_posix(),
                                    step="tests", params={"take": take, "flash": f}))
    return len(faces)
