"""The real pipeline's source: the session's geometric calibration and its synchronisation (no
truth on that path), and what it says when either is missing."""

from __future__ import annotations

import shutil

import numpy as np
import pytest

from studio.reconstruct.evaluate import mesh_depth_errors
from studio.reconstruct.pipeline import Reconstructor
from studio.reconstruct.sources import SessionSource, SourceError, camera_from_geometry
from studio.session import Session

TAKE = "neutral"


def test_cameras_come_from_the_stored_calibration(calibrated_shoot):
    from studio.calibration.geometric import load_rig_geometry
    from studio.synth.truth import GroundTruth

    src = SessionSource(calibrated_shoot / "session")
    cams, problems = src.cameras()
    gt = GroundTruth(calibrated_shoot / "truth")
    assert problems == [] and sorted(cams) == sorted(gt.cameras)
    geo = load_rig_geometry(calibrated_shoot / "session")
    for cid, cam in cams.items():
        true = gt.cameras[cid]
        assert np.allclose(cam.K, geo[cid].K) and np.allclose(cam.R, true.R) and np.allclose(cam.t, true.t)
        assert (cam.pair, cam.side, cam.filtered) == (true.pair, true.side, true.filter_name is not None)
        pts = np.array([[0.0, 0.0, 0.0], [30.0, -20.0, 40.0]])
        assert np.allclose(cam.project(pts), true.project(pts)[0], atol=1e-6)
    assert src.takes() == [TAKE]


def test_a_flash_reconstructed_from_the_session_alone(calibrated_shoot, record_property):
    """Frames from studio sync's FlashReader (decoded H.264, the nominal tone curves: the session
    has no radiometric calibration), cameras from the stored calibration."""
    from studio.synth.truth import GroundTruth

    with pytest.warns(UserWarning, match="no radiometric calibration"):
        src = SessionSource(calibrated_shoot / "session")
        flashes = src.flashes(TAKE)
        assert len(flashes) >= 2
        res = Reconstructor(src).flash(TAKE, flashes[0])
    assert sorted(res.pairs) == [1, 2, 3, 4] and res.mesh.n_faces > 5000
    me = mesh_depth_errors(GroundTruth(calibrated_shoot / "truth"), TAKE, res.flash, res.mesh.vertices,
                           res.mesh.faces)
    record_property("session_source", {k: me[k] for k in ("median", "p95", "coverage")})
    # the same sanity bound as the truth-timed decoded frames (tiny rig, ≈ 1.3 mm per pixel)
    assert me["median"] < 1.6 and me["coverage"] > 0.6, me
    src.close()


def test_missing_geometry_or_sync_says_what_to_run(calibrated_shoot, tmp_path):
    root = tmp_path / "session"
    shutil.copytree(calibrated_shoot / "session", root)
    # one camera's calibration gone: named, its pair skipped, the rest goes on
    (root / "calibration" / "geometric" / "cam6.json").unlink()
    src = SessionSource(root)
    cams, problems = src.cameras()
    assert "cam6" not in cams and any(p.startswith("cam6: no geometric calibration (run: studio calibrate geometric")
                                      for p in problems)
    rc = Reconstructor(src)
    assert sorted(rc.pairs) == [1, 2, 4] and any("pair 3: no right camera" in p for p in rc.camera_problems)
    # a take that is not synchronised, and a take that does not exist
    with pytest.raises(KeyError, match="no take 'nope'"):
        src.flashes("nope")
    # no calibration at all
    shutil.rmtree(root / "calibration" / "geometric")
    with pytest.raises(FileNotFoundError, match="run: studio calibrate geometric"):
        SessionSource(root)
    # no synchronisation
    other = tmp_path / "unsynced"
    shutil.copytree(calibrated_shoot / "session", other)
    shutil.rmtree(other / "sync")
    s = Session.open(other, check_files=False)
    s.update(lambda m: setattr(m, "artifacts", [a for a in m.artifacts if a.kind != "strobe-sync"]))
    with pytest.raises(FileNotFoundError, match="run: studio sync"):
        SessionSource(other)


def test_a_frame_that_cannot_be_read_skips_its_pair(calibrated_shoot):
    src = SessionSource(calibrated_shoot / "session")
    flashes = src.flashes(TAKE)
    with pytest.raises(SourceError, match="camera cam1"):
        src.image(TAKE, 10_000, "cam1")

    class OneBroken:
        cameras, flashes = src.cameras, src.flashes

        def image(self, take, flash, cam):
            if cam == "cam3":
                return src.image(take, 10_000, cam)   # out of range: a SourceError
            return src.image(take, flash, cam)

    res = Reconstructor(OneBroken()).flash(TAKE, flashes[0])
    assert res.pairs[2].skipped and any(p.startswith("pair 2: take 'neutral', flash 10000, camera cam3")
                                        for p in res.problems)
    assert res.mesh.n_faces > 1000


def test_a_calibration_for_another_image_size_is_refused(calibrated_shoot):
    from studio.calibration.geometric import load_camera_geometry

    s = Session.open(calibrated_shoot / "session", check_files=False)
    geo = load_camera_geometry(s, "cam1")
    geo.size = (geo.size[0] * 2, geo.size[1] * 2)
    cam = next(c for c in s.manifest.rig.cameras if c.id == "cam1")
    with pytest.raises(ValueError, match="camera cam1: its geometric calibration holds for 640×480"):
        camera_from_geometry(geo, cam)
