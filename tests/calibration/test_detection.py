"""Chart detection on the virtual shoot's decoded chart videos, against the true chart pose."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
import calibration_truth as T
from calibration_figures import FIGURES

from studio.calibration import (ChartDetection, ChartNotFound, WrongChart, average_frames, chart_video_path,
                                detect_chart, detection_from_corners, sample_patches)
from studio.calibration.geometry import project_mm
from studio.core.charts import CHART_NAMES, chart


def _detected(measurements, name):
    return {c: m for (n, c), m in measurements.items() if n == name and not isinstance(m, Exception)}


@pytest.mark.parametrize("name", CHART_NAMES)
def test_detected_corners_land_on_the_true_grid(measurements, truth, name):
    found = _detected(measurements, name)
    errors = np.concatenate([np.linalg.norm(m.detection.corners - T.corners(truth, name, c), axis=1)
                             for c, m in found.items()])
    FIGURES[f"detection {name}: cameras found by mcc"] = f"{len(found)}/8 ({', '.join(sorted(found))})"
    FIGURES[f"detection {name}: corner error px (median / max)"] = f"{np.median(errors):.2f} / {errors.max():.2f}"
    # every camera, including cam5 whose frame crops the SG's top row (mcc then places its grid
    # one row off; the shifted candidates of detection.py recover it)
    assert len(found) == 8
    assert all(m.detection.method == "mcc" and m.detection.ecc is not None for m in found.values())
    assert np.median(errors) < 1.0 and errors.max() < 2.0


def test_a_failed_detection_names_the_camera_and_the_way_out(measurements):
    failed = {k: m for k, m in measurements.items() if isinstance(m, Exception)}
    FIGURES["detection failures"] = "; ".join(f"{n}/{c}: {type(e).__name__}"
                                              for (n, c), e in sorted(failed.items())) or "none"
    for (name, cam), exc in failed.items():
        assert isinstance(exc, (ChartNotFound, WrongChart))
        assert cam in str(exc) and name in str(exc) and "click the four corners" in str(exc)


def test_detection_round_trips_through_json(measurements):
    d = measurements["sg140", "cam1"].detection
    back = ChartDetection.from_dict(json.loads(json.dumps(d.to_dict())))
    assert back.chart == d.chart and back.method == "mcc" and back.image_size == d.image_size
    np.testing.assert_allclose(back.corners, d.corners)
    assert back.cost == pytest.approx(d.cost) and back.ecc == pytest.approx(d.ecc)
    manual = detection_from_corners(d.corners, "sg140", d.image_size, camera="cam1")
    assert ChartDetection.from_dict(manual.to_dict()).method == "manual"


@pytest.mark.parametrize("name", CHART_NAMES)
def test_manual_corners_give_the_same_samples_as_mcc(session, measurements, truth, name):
    avg = average_frames(chart_video_path(session, name, "cam2"))
    ch = chart(name)
    auto = sample_patches(avg.mean, measurements[name, "cam2"].detection, ch)
    # a supervisor's clicks: the true corners, each off by up to a pixel
    clicks = T.corners(truth, name, "cam2") + np.random.default_rng(5).uniform(-1, 1, (4, 2))
    manual = sample_patches(avg.mean, detection_from_corners(clicks, name, avg.image_size), ch)
    both = auto.ok & manual.ok
    diff = np.abs(auto.mean[both] - manual.mean[both])
    FIGURES[f"manual vs mcc samples {name} cam2: |Δcode| median / max"] = f"{np.median(diff):.4f} / {diff.max():.4f}"
    assert both.sum() >= 0.8 * len(ch.spectra)
    assert np.median(diff) < 0.002 and diff.max() < 0.01


def test_manual_corners_are_checked():
    square = np.array([[10, 10], [200, 12], [198, 150], [12, 148]], float)
    detection_from_corners(square, "colorchecker24", (320, 240))
    with pytest.raises(ValueError, match="anticlockwise"):
        detection_from_corners(square[::-1], "colorchecker24", (320, 240))
    with pytest.raises(ValueError, match="convex"):
        detection_from_corners(square[[0, 2, 1, 3]], "colorchecker24", (320, 240))
    with pytest.raises(ValueError, match="unknown chart"):
        detection_from_corners(square, "it8", (320, 240))


def test_manual_corners_are_refined_when_the_image_is_given(session, truth):
    avg = average_frames(chart_video_path(session, "colorchecker24", "cam3"))
    true = T.corners(truth, "colorchecker24", "cam3")
    clicks = true + np.random.default_rng(1).uniform(-4, 4, (4, 2))
    d = detection_from_corners(clicks, "colorchecker24", avg.image_size, refine_on=avg.mean)
    assert d.ecc is not None
    assert np.linalg.norm(d.corners - true, axis=1).max() < 1.5 < np.linalg.norm(clicks - true, axis=1).max()


def test_wrong_chart_is_named(session):
    cc = average_frames(chart_video_path(session, "colorchecker24", "cam1")).mean
    sg = average_frames(chart_video_path(session, "sg140", "cam1")).mean
    with pytest.raises(WrongChart, match="looks like colorchecker24") as e:
        detect_chart(cc, "sg140", camera="cam1")
    assert e.value.camera == "cam1" and e.value.found == "colorchecker24"
    with pytest.raises(WrongChart, match="looks like sg140"):
        detect_chart(sg, "colorchecker24", camera="cam1")


def test_blank_image_is_not_a_chart():
    with pytest.raises(ChartNotFound, match="colorchecker24 not found in cam4.*click the four corners"):
        detect_chart(np.full((240, 320, 3), 0.2, np.float32), "colorchecker24", camera="cam4")
    noise = np.random.default_rng(0).uniform(0, 1, (240, 320, 3)).astype(np.float32)
    with pytest.raises((ChartNotFound, WrongChart)):
        detect_chart(noise, "sg140", camera="cam4")


@pytest.mark.parametrize("name, camera, keystone, must_land",
                         [("colorchecker24", "cam1", 1.0, (0.0, 1.0, 2.0)), ("sg140", "cam2", 0.75, (0.0, 1.0))])
def test_detection_survives_perspective_and_blur(session, truth, name, camera, keystone, must_land):
    """A decoded frame re-rendered at an oblique view (a keystone homography: one side ≈ 20 %
    shorter for ``keystone`` 1) and defocused by a Gaussian of σ 0, 1, 2 px.

    The Classic lands at every blur. The SG's gaps are ≈ 2.5 px in these 320 × 240 frames: at
    σ = 2 px they vanish and mcc loses the grid — the clear error (and the manual corners) is
    then what the supervisor gets, which is checked too.
    """
    avg = average_frames(chart_video_path(session, name, camera))
    h, w = avg.mean.shape[:2]
    src = np.float32([[0, 0], [w, 0], [w, h], [0, h]])
    dst = src + keystone * np.float32([[0.04 * w, 0.10 * h], [-0.04 * w, 0], [-0.10 * w, 0], [0.08 * w, -0.08 * h]])
    Hw = cv2.getPerspectiveTransform(src, dst)
    true = project_mm(Hw, T.corners(truth, name, camera))
    results = []
    for sigma in (0.0, 1.0, 2.0):
        img = cv2.warpPerspective(avg.mean, Hw, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
        if sigma:
            img = cv2.GaussianBlur(img, (0, 0), sigma)
        try:
            d = detect_chart(img, name, camera=camera)
        except (ChartNotFound, WrongChart) as exc:
            assert sigma not in must_land, f"σ {sigma}: {exc}"
            assert "click the four corners" in str(exc)
            results.append("not found")
            continue
        err = float(np.linalg.norm(d.corners - true, axis=1).max())
        results.append(f"{err:.2f}")
        assert err < 1.5, f"σ {sigma}: corners {err:.2f} px off"
    FIGURES[f"detection {name} {camera} keystone {keystone:g} + blur σ 0/1/2 px: max corner error px"] = \
        " / ".join(results)


def test_a_poor_detection_cost_asks_for_the_corners(session):
    img = average_frames(chart_video_path(session, "colorchecker24", "cam3")).mean
    with pytest.raises(ChartNotFound, match=r"cam3 \(detection cost 0\.0\d+ above 0\.001\)"):
        detect_chart(img, "colorchecker24", camera="cam3", max_cost=0.001, check_others=False)
