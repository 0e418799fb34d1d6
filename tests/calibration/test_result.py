"""The stored calibration: JSON round trip, validation, thresholds, the session store."""

from __future__ import annotations

import json

import numpy as np
import pytest

from studio.calibration import store
from studio.calibration.result import CameraCalibration, PatchTable, Review, Thresholds, badge
from studio.core.spectra import WAVELENGTHS


def _tone():
    from studio.core.tone_curve import fit_tone
    code = np.linspace(0.05, 0.95, 12)[:, None].repeat(3, axis=1)
    return fit_tone(code, code ** 2.2, model="gamma", folds=0)


def _calibration(j: int = 5) -> CameraCalibration:
    rng = np.random.default_rng(0)
    code = rng.uniform(0.1, 0.9, (j, 3))
    patches = PatchTable(chart=["colorchecker24"] * j, name=[f"p{i}" for i in range(j)], code=code,
                         observed=code ** 2.2, predicted=code ** 2.2 + 0.01, heldout=code ** 2.2 + 0.02,
                         delta_e=rng.uniform(0, 1, j), heldout_delta_e=rng.uniform(0, 2, j),
                         flag=["ok"] * (j - 1) + ["saturated"], radiance=rng.uniform(0, 1, (j, 33)),
                         neutral=[True] + [False] * (j - 1))
    return CameraCalibration("cam1", WAVELENGTHS, rng.uniform(0, 1, (33, 3)), np.full((33, 3), 0.01),
                             alpha=0.3, method="prior", tone=_tone().to_dict(),
                             tone_samples={"code": code.tolist(), "linear": (code ** 2.2).tolist()},
                             patches=patches, detections={"colorchecker24": {"method": "mcc"}},
                             stats={"heldout_median_de": 0.8}, review=Review("accepted", "sam"))


def test_round_trip_through_json():
    cal = _calibration()
    back = CameraCalibration.from_dict(json.loads(json.dumps(cal.to_dict())))
    np.testing.assert_array_equal(back.curves, cal.curves)
    np.testing.assert_array_equal(back.patches.radiance, cal.patches.radiance)
    assert back.patches.flag == cal.patches.flag and back.review.status == "accepted"
    assert back.patches.used.tolist() == [True] * 4 + [False]
    np.testing.assert_allclose(back.patches.residual, -0.01)
    grid = np.linspace(0.1, 0.9, 5)[:, None].repeat(3, axis=1)
    np.testing.assert_allclose(back.tone_curve().decode(grid), _tone().decode(grid))
    assert back.patches.key(2) == "colorchecker24/p2"


def test_bad_files_are_refused_clearly():
    d = _calibration().to_dict()
    with pytest.raises(ValueError, match="version 99"):
        CameraCalibration.from_dict({**d, "version": 99})
    with pytest.raises(ValueError, match="not a radiometric calibration"):
        CameraCalibration.from_dict({**d, "format": "x"})
    with pytest.raises(ValueError, match="missing field 'curves'"):
        CameraCalibration.from_dict({k: v for k, v in d.items() if k != "curves"})
    with pytest.raises(ValueError, match="unknown flags"):
        PatchTable.from_dict({**d["patches"], "flag": ["ok"] * 4 + ["weird"]})
    with pytest.raises(ValueError, match="rows"):
        PatchTable.from_dict({**d["patches"], "name": ["a"]})
    with pytest.raises(ValueError, match="review status"):
        Review("maybe")


def test_thresholds_give_badges():
    t = Thresholds.from_dict({"heldout_median_de": [0.5, 1.0], "unknown": 1})
    assert t.checks({"heldout_median_de": 0.8, "tone_rms": 0.001}) == {"heldout_median_de": "warn",
                                                                        "tone_rms": "pass"}
    assert badge(float("nan"), 1, 2) == "fail" and badge(3, 1, 2) == "fail" and badge(1, 1, 2) == "pass"
    assert Thresholds.from_dict(json.loads(json.dumps(t.to_dict()))) == t


def _session(tmp_path):
    from studio.session import Manifest, Session
    from tests.session.conftest import make_rig
    return Session.create(tmp_path / "s", Manifest("t", make_rig()))


def test_store_keeps_each_camera_apart_and_records_artifacts(tmp_path):
    s = _session(tmp_path)
    cal1, cal2 = _calibration(), _calibration()
    cal2.camera = "cam2"
    store.save_calibration(s, cal1)
    store.save_calibration(s.root, cal2)
    assert sorted(store.load_calibrations(s.root)) == ["cam1", "cam2"]
    assert {a.name for a in type(s).open(s.root).manifest.artifacts} == {"radiometric-cam1", "radiometric-cam2"}
    store.set_review(s.root, "cam2", "rejected", "sam", "chart too dark")
    assert store.load_calibration(s.root, "cam2").review.note == "chart too dark"
    assert store.load_calibration(s.root, "cam1").review.status == "accepted"   # untouched
    with pytest.raises(FileNotFoundError, match="cam3 has no radiometric calibration"):
        store.load_calibration(s.root, "cam3")
    (s.root / store.calibration_path("cam1")).write_text("{ half a file")
    with pytest.raises(store.CalibrationStoreError, match="cam1.json: unreadable"):
        store.load_calibrations(s.root)


def test_manual_corners_and_thresholds_round_trip(tmp_path):
    s = _session(tmp_path)
    assert store.manual_corners(s) == {} and store.load_thresholds(s) == Thresholds()
    c = [[1, 2], [30, 2], [30, 20], [1, 20]]
    store.save_manual_corners(s, "cam2", "sg140", c)
    np.testing.assert_array_equal(store.manual_corners(s.root)["cam2"]["sg140"], c)
    with pytest.raises(ValueError, match="4 finite"):
        store.save_manual_corners(s, "cam2", "sg140", c[:3])
    store.save_manual_corners(s, "cam2", "sg140", None)
    assert store.manual_corners(s) == {}
    t = Thresholds(tone_rms=(0.005, 0.01))
    store.save_thresholds(s, t)
    assert store.load_thresholds(s.root) == t
