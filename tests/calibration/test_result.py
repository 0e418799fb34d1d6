"""The stored calibration: JSON round trip, validation, thresholds."""

from __future__ import annotations

import json

import numpy as np
import pytest

from studio.calibration.result import CameraCalibration, PatchTable, Review, Thresholds, badge
from studio.core.spectra import WAVELENGTHS


def _calibration(j: int = 5) -> CameraCalibration:
    rng = np.random.default_rng(0)
    code = rng.uniform(0.1, 0.9, (j, 3))
    patches = PatchTable(chart=["colorchecker24"] * j, name=[f"p{i}" for i in range(j)], code=code,
                         observed=code ** 2.2, predicted=code ** 2.2 + 0.01, heldout=code ** 2.2 + 0.02,
                         delta_e=rng.uniform(0, 1, j), heldout_delta_e=rng.uniform(0, 2, j),
                         flag=["ok"] * (j - 1) + ["saturated"], radiance=rng.uniform(0, 1, (j, 33)),
                         neutral=[True] + [False] * (j - 1))
    return CameraCalibration("cam1", WAVELENGTHS, rng.uniform(0, 1, (33, 3)), np.full((33, 3), 0.01),
                             alpha=0.3, method="prior", tone={"name": "bt709"},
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
    assert back.tone_curve().name == "bt709" and back.patches.key(2) == "colorchecker24/p2"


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
