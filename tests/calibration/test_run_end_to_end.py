"""`studio run` from footage to meshes on a tiny virtual shoot: every registered step, in order,
through the real steps (radiometric calibration → sync → geometric calibration → reconstruction →
performance capture; the latter's own figures are tests/perfcap's)."""

from __future__ import annotations

import contextlib
import io
import json
import shutil

import numpy as np

from studio.cli import main
from studio.reconstruct.ply import read_flash_ply


def test_studio_run_takes_the_footage_to_a_mesh_per_flash(shoot, tmp_path):
    root = tmp_path / "session"
    shutil.copytree(shoot.session, root)
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = main(["run", str(root), "--quiet", "--json"])
    report = json.loads(out.getvalue())
    states = {(s["step"], s["subject"]): s["state"] for s in report["steps"]}
    assert {step for step, _ in states} == {"calibrate radiometric", "sync", "calibrate geometric", "reconstruct",
                                            "perfcap"}
    assert code == 0 and set(states.values()) == {"done"}, report["failed"]
    summary = json.loads((root / "reconstruction" / "neutral" / "summary.json").read_text())
    meshes = [e for e in summary["flashes"] if e["triangles"]]
    assert meshes, summary
    # the mesh is the face, in the calibrated rig frame (mm): near the true surface after the
    # rig frames are aligned is the reconstruction tests' business; here, a face-sized surface
    mesh = read_flash_ply(root / "reconstruction" / "neutral" / f"flash-{meshes[0]['flash']:04d}.ply")
    extent = np.ptp(mesh.vertices, axis=0)
    assert 80 < extent.max() < 400, extent
    # and the performance capture's time-sampled mesh of the take
    assert (root / "perfcap" / "neutral" / "neutral.usda").is_file()
    # nothing left to do
    with contextlib.redirect_stdout(io.StringIO()):
        assert main(["run", str(root), "--quiet"]) == 0
