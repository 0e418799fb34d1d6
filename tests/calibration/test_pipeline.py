"""The radiometric calibration end to end on the virtual shoot: recovery of the ground truth,
re-solve after exclusions, failures that lose nothing, manual corners, the pair model, the CLI."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from calibration_figures import FIGURES

from studio.calibration import store
from studio.calibration.pipeline import calibrate_session, pair_model, resolve
from studio.cli import main as cli
from studio.core.primaries import SixPrimaryModel
from studio.core.radiometric import relative_full_scale_rmse
from studio.session import Session


@pytest.fixture(scope="module")
def calibrated(shoot, tmp_path_factory):
    """A copy of the shared shoot (this module writes into it), calibrated once."""
    root = tmp_path_factory.mktemp("calibrated") / "session"
    shutil.copytree(shoot.session, root)
    run = calibrate_session(None, root)
    FIGURES["pipeline: 8 cameras (s)"] = round(run.seconds, 1)
    return root, run


def test_every_camera_recovers_the_true_response_and_tone_curve(calibrated, truth):
    root, run = calibrated
    assert run.errors == {} and sorted(run.calibrations) == [f"cam{i}" for i in range(1, 9)]
    rmse, tone_err, de = {}, {}, {}
    for cam, cal in run.calibrations.items():
        v = truth.camera(cam)
        light = np.asarray(cal.provenance["light"])
        rmse[cam] = relative_full_scale_rmse(cal.curves, v.response, light)
        # tone: over the chart's code range, the decoded value vs the truth, up to each channel's
        # scale (exposure and gain are not observable without RAW; the response carries the scale)
        code = cal.patches.code[cal.patches.used]
        true_linear = v.tone.decode(code) / v.gains[None, :]
        decoded = cal.tone_curve().decode(code)
        scale = (decoded * true_linear).sum(axis=0) / (true_linear ** 2).sum(axis=0)
        tone_err[cam] = np.abs(decoded - scale * true_linear)   # (patches, 3); white reads 1
        de[cam] = cal.stats["heldout_median_de"]
        assert cal.stats["patches_used"] >= 20 and set(cal.baselines) == {"pinv", "tikhonov"}
    mean_rmse = float(np.mean([r.mean() for r in rmse.values()]))
    FIGURES["pipeline: response RMSE, mean over cameras (% of peak)"] = round(100 * mean_rmse, 2)
    tone_all = np.concatenate([t.ravel() for t in tone_err.values()])
    FIGURES["pipeline: tone error over every patch, p95 / max (linear, white = 1)"] = (
        round(float(np.percentile(tone_all, 95)), 4), round(float(tone_all.max()), 4))
    FIGURES["pipeline: response RMSE per camera, worst (% of peak)"] = round(100 * max(r.mean() for r in rmse.values()), 2)
    FIGURES["pipeline: held-out median ΔE00 clear / filtered"] = (
        round(float(np.median([de[c] for c in de if int(c[3:]) % 2])), 2),
        round(float(np.median([de[c] for c in de if not int(c[3:]) % 2])), 2))
    assert mean_rmse < 0.03                                   # the target
    assert max(r.mean() for r in rmse.values()) < 0.04        # worst camera
    assert np.percentile(tone_all, 95) < 0.01 and tone_all.max() < 0.015   # ≈ 1 % in linear value
    assert all(de[c] <= 1.0 for c in de if int(c[3:]) % 2)    # clear cameras: ΔE00 ≤ 1 held out
    # stored, recorded, and read back identical
    back = store.load_calibrations(root)
    np.testing.assert_array_equal(back["cam3"].curves, run.calibrations["cam3"].curves)
    assert {a.name for a in Session.open(root).manifest.artifacts} >= {f"radiometric-cam{i}" for i in range(1, 9)}


def test_resolve_after_excluding_patches(calibrated):
    root, run = calibrated
    cal = store.load_calibration(root, "cam1")
    keys = [cal.patches.key(i) for i in np.flatnonzero(cal.patches.used)[:3]]
    again = resolve(cal, keys)
    flags = dict(zip((again.patches.key(i) for i in range(len(again.patches))), again.patches.flag))
    assert all(flags[k] == "excluded" for k in keys) and again.excluded == keys
    assert again.stats["patches_used"] == cal.stats["patches_used"] - 3
    assert again.review.status == "pending" and again.provenance["resolved_from"] == cal.provenance["created"]
    # bringing them back gives the original fit
    back = resolve(again, [])
    np.testing.assert_allclose(back.curves, cal.curves, rtol=1e-6, atol=1e-9)
    with pytest.raises(ValueError, match="unknown patches"):
        resolve(cal, ["colorchecker24/no such patch"])


def test_a_failing_camera_is_named_and_loses_nothing(calibrated):
    root, _ = calibrated
    before = (root / store.calibration_path("cam3")).read_bytes()
    s = Session.open(root)
    for cap in s.manifest.calibration.charts:     # cam3's chart footage is damaged
        (root / cap.videos["cam3"].path).write_bytes(b"\x00" * 4096)
    run = calibrate_session(None, root, ["cam3", "cam4"])
    assert list(run.errors) == ["cam3"] and "cam3" in run.errors["cam3"] and list(run.calibrations) == ["cam4"]
    assert (root / store.calibration_path("cam3")).read_bytes() == before   # kept as it was


def test_manual_corners_are_used_on_the_next_run(calibrated):
    root, run = calibrated
    det = run.calibrations["cam5"].detections["colorchecker24"]
    store.save_manual_corners(root, "cam5", "colorchecker24", np.asarray(det["corners"]) + 0.3)
    again = calibrate_session(None, root, ["cam5"])
    cal = again.calibrations["cam5"]
    assert cal.detections["colorchecker24"]["method"] == "manual"
    assert cal.provenance["inputs"]["manual_corners"] == ["colorchecker24"]
    np.testing.assert_allclose(cal.curves, run.calibrations["cam5"].curves, rtol=0.05, atol=0.01 * cal.curves.max())


def test_pair_model_needs_accepted_calibrations_and_matches_the_truth(calibrated, truth):
    root, _ = calibrated
    with pytest.raises(ValueError, match="not accepted"):
        pair_model(root, 4)
    for cam in ("cam7", "cam8"):
        store.set_review(root, cam, "accepted", "test")
    model = pair_model(root, 4, lut_size=(24, 24))
    left, right = truth.pair(4)
    light = np.asarray(store.load_calibration(root, "cam7").provenance["light"])
    true = SixPrimaryModel(left.response, right.response, light, lut_size=(24, 24))
    mel, hb = np.meshgrid(np.linspace(0.02, 0.3, 5), np.linspace(0.005, 0.2, 5))
    a, b = model.render(mel.ravel(), hb.ravel()), true.render(mel.ravel(), hb.ravel())
    # six-primary skin pixels within 3 % of the brightest skin value of each channel
    assert np.max(np.abs(a - b) / b.max(axis=0)) < 0.03


def test_cli_calibrates_and_reviews(calibrated, capsys):
    root, _ = calibrated
    assert cli(["calibrate", "radiometric", str(root), "--camera", "cam1", "--json", "--quiet"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert [r["camera"] for r in out["cameras"]] == ["cam1"] and out["cameras"][0]["heldout_median_de"] < 1.0
    assert cli(["calibrate", "radiometric", str(root), "--camera", "cam1", "--quiet"]) == 0
    table = capsys.readouterr().out
    assert "ΔE00 med (held out)" in table and "cam1" in table and "PASS" in table
    assert cli(["calibrate", "review", str(root), "cam1", "--reject", "--reviewer", "sam", "--note", "glare"]) == 0
    assert store.load_calibration(root, "cam1").review.note == "glare"
    assert cli(["calibrate", "radiometric", str(root / "nope")]) == 2
    assert cli(["calibrate", "radiometric", str(root), "--camera", "cam9"]) == 2
    assert "unknown cameras" in capsys.readouterr().err


def test_demo_calibrates_once_then_reuses(shoot, tmp_path):
    from studio.cli.demo import _calibrate

    root = tmp_path / "session"
    shutil.copytree(shoot.session, root)
    first = _calibrate(root, quiet=True)
    assert [r["camera"] for r in first["cameras"]] == [f"cam{i}" for i in range(1, 9)] and not first["errors"]
    assert "PASS" in first["table"] and "(" in first["table"]        # filtered cameras' ΔE in brackets
    stamp = (root / store.calibration_path("cam1")).stat().st_mtime_ns
    again = _calibrate(root, quiet=True)                              # stored: reused, not re-run
    assert (root / store.calibration_path("cam1")).stat().st_mtime_ns == stamp
    assert [r["camera"] for r in again["cameras"]] == [r["camera"] for r in first["cameras"]]


def test_a_garbled_video_and_one_of_another_size_fail_their_cameras_only(shoot, tmp_path):
    """Issue 14 §4: a garbled H.264 payload in one chart video (container intact) crashed the whole
    calibration with FFmpeg's InvalidDataError and the cameras already measured were not saved; a
    video of another resolution than its camera was never reported. Now each is its camera's
    error, naming it, and the other cameras are calibrated and saved."""
    from faults_support import garble_h264
    from studio.session import VideoReader, VideoWriter

    root = tmp_path / "session"
    shutil.copytree(shoot.session, root)
    s = Session.open(root)
    for cap in s.manifest.calibration.charts:
        garble_h264(root / cap.videos["cam2"].path)
        path = root / cap.videos["cam4"].path      # cam4's footage re-encoded at half size
        with VideoReader(path) as r:
            frames = [f[::2, ::2].copy() for f in r.frames()]
        with VideoWriter(path, 160, 120, 29.97) as w:
            for f in frames:
                w.write(f)
    run = calibrate_session(None, root, ["cam1", "cam2", "cam4"])
    assert list(run.calibrations) == ["cam1"] and sorted(run.errors) == ["cam2", "cam4"]
    assert "camera cam2" in run.errors["cam2"] and "damaged" in run.errors["cam2"]
    assert "camera cam4" in run.errors["cam4"] and "160×120" in run.errors["cam4"] and "320×240" in run.errors["cam4"]
    assert store.load_calibration(root, "cam1").camera == "cam1"           # saved, on disk
    assert not (root / store.calibration_path("cam2")).exists()
    names = {a.name for a in Session.open(root).manifest.artifacts}
    assert any("cam1" in n for n in names) and not any("cam2" in n or "cam4" in n for n in names)
    assert Session.open(root).verify_videos()                              # the session check names them too
