"""Patch values from the decoded chart videos against the ground truth's camera model."""

from __future__ import annotations

import numpy as np
import pytest
import calibration_truth as T
from calibration_figures import FIGURES

from studio.calibration import (ChartFootageError, average_frames, chart_video_path, detection_from_corners,
                                measure_camera, sample_patches)
from studio.calibration.geometry import project_mm
from studio.calibration.sampling import DARK_CODE, SATURATED_CODE
from studio.engine.jobs import run_inline
from studio.core.charts import CHART_NAMES, chart


@pytest.mark.parametrize("name", CHART_NAMES)
def test_patch_codes_match_the_true_camera(measurements, truth, name):
    errs, bias = [], []
    for (n, cam), m in measurements.items():
        if n != name or isinstance(m, Exception):
            continue
        d = m.codes[m.ok] - T.codes(truth, name, cam)[m.ok]
        errs.append(np.abs(d).ravel())
        bias.append(d.ravel())
    e, b = np.concatenate(errs), np.concatenate(bias)
    FIGURES[f"patch codes {name}: |error| median / p95 (code values; 1/255 = 0.0039)"] = \
        f"{np.median(e):.4f} / {np.percentile(e, 95):.4f}, bias {np.mean(b):+.4f}"
    assert np.median(e) < 0.004 and np.percentile(e, 95) < 0.012


def test_flags_and_shapes(measurements):
    m = measurements["colorchecker24", "cam1"]
    assert m.codes.shape == (24, 3) and m.std.shape == (24, 3) and m.temporal_std.shape == (24, 3)
    assert m.n_frames == 4 and len(m.flags) == 24 and set(m.flags) <= {"ok", "saturated", "dark", "outside"}
    assert m.ok.sum() >= 18
    # H.264 codes a still chart's later frames mostly as copies of the first (skipped blocks),
    # so the frames hardly differ: the frame average removes little noise, the patch mean the rest
    assert np.all(m.temporal_std >= 0)
    FIGURES["temporal std between frames, cam1 Classic (median over patches, code values)"] = \
        f"{np.median(m.temporal_std[m.ok]):.5f} vs spatial std {np.median(m.std[m.ok]):.5f}"


def test_cropped_patches_are_flagged_outside(measurements):
    """The tiny preset's 4:3 frames cut the charts' edges in some cameras (e.g. the SG's bottom
    row in cam1): exactly the patches whose sampling square leaves the frame are "outside"."""
    n_outside = 0
    for (name, cam), m in measurements.items():
        if isinstance(m, Exception):
            continue
        ch = chart(name)
        H = m.detection.homography()
        half = ch.patch_mm / 4
        w, h = m.detection.image_size
        for p, c in enumerate(ch.patch_centres_mm()):
            quad = project_mm(H, c + np.array([[-half, half], [half, half], [half, -half], [-half, -half]]))
            inside = np.floor(quad.min()) >= 0 and np.ceil(quad[:, 0].max()) < w and np.ceil(quad[:, 1].max()) < h
            assert (m.flags[p] != "outside") == inside, (name, cam, p, m.flags[p], quad)
            n_outside += not inside
    FIGURES["patches outside the frame (all cameras, both charts)"] = n_outside
    assert n_outside > 0


def test_saturated_and_dark_patches_are_flagged(session, measurements):
    m = measurements["colorchecker24", "cam2"]
    avg = average_frames(chart_video_path(session, "colorchecker24", "cam2"))
    ch = chart("colorchecker24")
    bright = sample_patches(np.clip(avg.mean * 1.8, 0, 1), m.detection, ch)
    white = ch.patch_names.index("white 9.5 (.05 D)")
    assert bright.flags[white] == "saturated"
    assert all(f == "saturated" for f, v in zip(bright.flags, bright.mean.max(axis=1)) if v >= SATURATED_CODE)
    dim = sample_patches(avg.mean * 0.15, m.detection, ch)
    black = ch.patch_names.index("black 2 (1.5 D)")
    assert dim.flags[black] == "dark" and dim.flags[white] == "ok"
    assert all((f == "dark") == (v < DARK_CODE) for f, v in zip(dim.flags, dim.mean.max(axis=1)) if f != "outside")


def test_a_camera_measured_from_clicked_corners(session, measurements, truth):
    """The fallback when detection fails: cam5's SG (cropped by the frame; mcc needs help there)."""
    failed = [k for k, m in measurements.items() if isinstance(m, Exception)]
    name, cam = failed[0] if failed else ("sg140", "cam5")
    clicks = T.corners(truth, name, cam)
    m = measure_camera(session, cam, name, manual=clicks)
    assert m.detection.method == "manual" and m.detection.cost is None
    err = np.abs(m.codes[m.ok] - T.codes(truth, name, cam)[m.ok])
    FIGURES[f"manual corners {name}/{cam}: |code error| median"] = f"{np.median(err):.4f} ({m.ok.sum()} ok patches)"
    assert m.ok.sum() >= 0.6 * len(m.flags) and np.median(err) < 0.005


def test_frame_average_is_robust_to_short_and_bad_footage(session, tmp_path):
    path = chart_video_path(session, "sg140", "cam3")
    avg = average_frames(path, 100, camera="cam3")
    assert avg.n_frames == 4 and avg.asked == 100 and avg.mean.shape == (240, 320, 3)
    assert avg.mean.dtype == np.float32 and 0 <= avg.mean.min() and avg.mean.max() <= 1 and avg.std.max() > 0
    bad = tmp_path / "cam3.mp4"
    bad.write_bytes(b"not a video at all" * 100)
    with pytest.raises(ChartFootageError, match=r"camera cam3.*cam3\.mp4"):
        average_frames(bad, camera="cam3")
    with pytest.raises(ChartFootageError, match="cam9 has no footage of chart sg140"):
        chart_video_path(session, "sg140", "cam9")
    with pytest.raises(ChartFootageError, match="no footage of chart it8"):
        chart_video_path(session, "it8", "cam1")


def test_measure_camera_reports_progress_as_an_engine_step(session):
    job = run_inline(lambda ctx: measure_camera(session, "cam4", "colorchecker24", n_frames=2, ctx=ctx))
    assert job.error is None, job.error_traceback
    m = job.result()
    assert m.n_frames == 2 and m.camera == "cam4"
    assert job.fraction == 1.0 and "measured" in job.message


def test_manual_corners_of_another_image_size_are_refused(session):
    d = detection_from_corners([[10, 10], [100, 10], [100, 80], [10, 80]], "colorchecker24", (160, 120))
    with pytest.raises(ValueError, match="160×120 image"):
        measure_camera(session, "cam1", "colorchecker24", manual=d)


def test_measure_camera_stops_when_cancelled(session):
    from studio.engine.jobs import Cancelled

    class CancelAfterFirstFrame:
        calls = 0

        def progress(self, fraction, message=""):
            self.calls += 1
            if self.calls > 1:
                raise Cancelled("cancelled by the test")

        def subrange(self, start, stop):
            return self

    with pytest.raises(Cancelled):   # a measurement that decodes (an earlier test's is cached)
        measure_camera(session, "cam1", "sg140", ctx=CancelAfterFirstFrame(), cache=False)
