"""The geometric calibration's store: what the reconstruction reads (studio.calibration.geometric)."""

from __future__ import annotations

import numpy as np
import pytest

from studio.calibration.geometric import (CameraGeometry, GeometryStoreError, load_camera_geometry,
                                          load_rig_geometry, save_camera_geometry)
from studio.session import Session


@pytest.fixture
def session(tmp_path):
    """An empty session of a four-camera rig (two pairs)."""
    from studio.session import Calibration, Camera, Manifest, Rig

    cams = [Camera(f"cam{n}", n, (n + 1) // 2, "left" if n % 2 else "right",
                   None if n % 2 else "bandpass-500-600", "test camcorder", (640, 480), 29.97)
            for n in range(1, 5)]
    rig = Rig("test rig", 29.97, cams, [], {"freq_hz": 29.97, "width_us": 2000, "phase_us": 0})
    root = tmp_path / "s"
    Session.create(root, Manifest("t", rig, [], Calibration(), [], None, {"kind": "synthetic"}))
    return root


def _geo(cam, angle=0.1):
    c, s = np.cos(angle), np.sin(angle)
    R = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    K = np.array([[900.0, 0, 320], [0, 900, 240], [0, 0, 1]])
    return CameraGeometry(cam, K, [-0.1, 0.02, 0, 0], R, [10.0, -5.0, 600.0], (640, 480), rms_px=0.21,
                          sigma={"fx": 0.8}, views_used=["board/1:12"], views_rejected={"board/1:40": "blurred"},
                          provenance={"rig_frame": "cam1", "distortion_model": "k1k2"})


def test_round_trip_with_artifact_and_centre(session):
    save_camera_geometry(session, _geo("cam1"))
    got = load_camera_geometry(session, "cam1")
    ref = _geo("cam1")
    np.testing.assert_allclose(got.K, ref.K)
    np.testing.assert_allclose(got.dist, ref.dist)
    np.testing.assert_allclose(got.centre, -ref.R.T @ ref.t)
    assert got.views_rejected == {"board/1:40": "blurred"} and got.provenance["rig_frame"] == "cam1"
    arts = {a.name: a for a in Session.open(session, check_files=False).manifest.artifacts}
    assert arts["geometric-cam1"].kind == "geometric-calibration"


def test_missing_cameras_are_named_and_say_what_to_run(session):
    save_camera_geometry(session, _geo("cam1"))
    with pytest.raises(FileNotFoundError, match=r"cam2, cam3, cam4.*studio calibrate geometric"):
        load_rig_geometry(session)
    assert list(load_rig_geometry(session, require_all=False)) == ["cam1"]


def test_damaged_or_foreign_files_raise_naming_the_file(session):
    path = save_camera_geometry(session, _geo("cam1"))
    path.write_text("{not json")
    with pytest.raises(GeometryStoreError, match="cam1.json"):
        load_camera_geometry(session, "cam1")
    save_camera_geometry(session, _geo("cam2"))
    path.write_text(path.with_name("cam2.json").read_text())
    with pytest.raises(GeometryStoreError, match="holds camera 'cam2'"):
        load_camera_geometry(session, "cam1")


def test_not_a_rotation_or_not_finite_is_refused():
    with pytest.raises(ValueError, match="not a rotation"):
        CameraGeometry("cam1", np.eye(3), [0, 0, 0, 0], 2 * np.eye(3), [0, 0, 1], (10, 10))
    with pytest.raises(ValueError, match="not finite"):
        CameraGeometry("cam1", np.eye(3), [np.nan, 0, 0, 0], np.eye(3), [0, 0, 1], (10, 10))
