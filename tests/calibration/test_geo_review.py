"""The geometry & sync review's Qt-free layer on a virtual session calibrated by the real
pipeline (``geo_calibrated``): diagnostics measured from the session's own corners, badges that
follow the measured values and the thresholds, the mrcal checks behaving as their statistics
say, a re-solve after excluding views that changes the stored calibration, decisions and
thresholds persisted and read back."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from studio.app.geo_review import SYNC_SUBJECT, GeoReviewModel
from studio.app.geo_review_steps import load_geometry_review, resolve_geometry, save_decision
from studio.calibration.geometric import review_store
from studio.calibration.geometric.diagnostics import projection_difference, view_key
from studio.calibration.geometric.review import GeometryThresholds, camera_verdict
from studio.calibration.geometric.store import load_camera_geometry, load_rig_geometry

CAMERAS = tuple(f"cam{i}" for i in range(1, 9))
# the first test may build the shared shoot and its calibration (≈ 4 min on a loaded machine)
pytestmark = pytest.mark.timeout(900)


@pytest.fixture(scope="module")
def review(geo_calibrated, tmp_path_factory):
    """The review of a private copy of the calibrated session (read-only for the tests sharing it)."""
    root = tmp_path_factory.mktemp("geo-review") / "session"
    shutil.copytree(geo_calibrated[0].root, root)
    return load_geometry_review(None, root)


def _copy(review, tmp_path):
    root = tmp_path / "session"
    shutil.copytree(review.root, root)
    return load_geometry_review(None, root)


def test_every_camera_pair_and_recording_is_diagnosed_from_the_sessions_corners(review, geo_calibrated):
    assert sorted(review.diagnostics) == list(CAMERAS) and not review.errors and not review.notes
    stored = load_rig_geometry(review.root)
    for cam, d in review.diagnostics.items():
        g = stored[cam]
        assert d.views == sorted(g.views_used, key=view_key)
        # the residuals are the corners' own: their RMS is the stored fit's, near enough (PnP per view
        # with the rig's intrinsics vs the joint adjustment's board poses)
        assert 0.5 * g.rms_px < d.rms < 1.5 * g.rms_px
        assert d.points.shape == d.residuals.shape and len(d.points) == int(d.coverage.sum())
        assert d.view_rms.shape == (len(d.views),) and d.outlier_limit_px >= 0.5
        # the sweeps do not reach the image corners (notes/9.md): the coverage map says so
        assert 0 < d.coverage_share < 1 and (d.coverage == 0).any()
        cov = d.coverage > 0
        assert np.all(np.isfinite(d.uncertainty)) and np.all(d.uncertainty > 0)
        # extrapolating beyond the data is less certain than where corners were seen
        assert d.uncertainty[~cov].max() > np.median(d.uncertainty[cov])
        assert np.isfinite(d.cv_ratio[cov]).all() and len(d.halves[0]) + len(d.halves[1]) == len(d.views)
        assert set(d.params) >= {"fx", "fy", "cx", "cy", "k1", "tx (mm)"}
        assert d.params["fx"] == (pytest.approx(g.K[0, 0]), pytest.approx(g.sigma["fx"]))
    pairs = {p["pair"]: p for p in geo_calibrated[1]["pairs"]} if "pairs" in geo_calibrated[1] else {}
    assert sorted(review.pairs) == ["cam1-cam2", "cam3-cam4", "cam5-cam6", "cam7-cam8"]
    for name, p in review.pairs.items():
        assert 100 < p.baseline_mm < 120 and p.dy.size > 50 and p.dy_rms < 0.5
        assert np.isfinite(p.triangulation_rms_mm)
        if name in pairs:
            assert p.baseline_mm == pytest.approx(pairs[name]["baseline_mm"], abs=1e-3)
    boards = [b.recording for b in review.session.manifest.calibration.boards]
    assert sorted(review.sync) == sorted(boards)
    for rec, cams in review.sync.items():
        for cam, t in cams.items():
            assert t.synced and not t.missed, (rec, cam)
            assert t.found.sum() == sum(s == "seen" for s in t.pulse_status) == len(t.time_s)
            assert np.isfinite(t.edge_rms_us) and abs(t.drift_ppm) < 1000
    assert review.frames["cam1"].rgb.dtype == np.uint8 and len(review.frames["cam1"].points) >= 6
    assert review.rig["boards"].shape[1:] == (4, 3) and len(review.rig["frustums"]) == 8
    assert 400 < np.linalg.norm(review.rig["face"]) < 1200   # the face sits ≈ 0.7 m from the cameras


def test_badges_follow_the_measured_values_and_the_thresholds(review):
    model = GeoReviewModel()
    model.load(review)
    d = review.diagnostics["cam3"]
    v = model.cameras["cam3"]
    assert v.values["rms_px"] == pytest.approx(d.rms)
    assert v.values["empty_cells"] == pytest.approx(1 - d.coverage_share)
    just_above = GeometryThresholds(rms_px=(d.rms * 1.01, d.rms * 2))
    just_below = GeometryThresholds(rms_px=(d.rms * 0.5, d.rms * 0.99))
    between = GeometryThresholds(rms_px=(d.rms * 0.5, d.rms * 1.01))
    assert camera_verdict(d, just_above).badges["rms_px"] == "pass"
    assert camera_verdict(d, between).badges["rms_px"] == "warn"
    assert camera_verdict(d, just_below).badges["rms_px"] == "fail"
    assert model.set_thresholds(just_below) and model.cameras["cam3"].overall == "fail"
    # a pair's badge is its measured vertical disparity against the limit
    p = review.pairs["cam1-cam2"]
    model.set_thresholds(GeometryThresholds(dy_rms_px=(p.dy_rms * 1.01, 1.0), triangulation_rms_mm=(10, 20)))
    assert model.pairs["cam1-cam2"].badges == {"dy_rms_px": "pass", "triangulation_rms_mm": "pass"}
    model.set_thresholds(GeometryThresholds(edge_rms_us=(0.0, 0.0)))
    assert model.sync_overall() == "fail"
    with pytest.raises(ValueError, match="pass .* must be ≤ warn"):
        GeometryThresholds.from_dict({"rms_px": [0.3, 0.1]})


def test_uncertainty_falls_with_more_views_and_cross_validation_agrees_with_it(review):
    """The projection σ of half the views is larger than that of all of them (≈ √2: the
    estimator's error falls as data is added), and the two halves' difference is of the size
    their σ predicts (mrcal's check: not ≫ 1 where corners were seen)."""
    from studio.calibration.geometric.diagnostics import _fit_half, _terms, projection_sigma

    dets = review.views.detections
    ratios = []
    for cam in ("cam1", "cam4", "cam6"):
        g, d = review.geometries[cam], review.diagnostics[cam]
        half = [dets[cam][v] for v in d.halves[0]]
        Kh, dh, covh = _fit_half(half, g.size, g, _terms(g))
        sig_half = projection_sigma(g.size, Kh, dh, covh, _terms(g))
        cov = d.coverage > 0
        ratios.append(np.median(sig_half[cov]) / np.median(d.uncertainty[cov]))
        assert np.percentile(d.cv_ratio[cov], 95) < 5.0
    assert all(1.1 < r < 2.5 for r in ratios), ratios
    # the projection difference of a model with itself is 0; a principal point moved with the
    # camera turned to match costs nothing either (only the lens' own difference counts)
    g = review.geometries["cam2"]
    assert projection_difference(g.size, g.K, g.dist, g.K, g.dist).max() < 1e-6


def test_excluding_views_re_solves_the_rig_and_persists(review, tmp_path):
    r = _copy(review, tmp_path)
    model = GeoReviewModel()
    model.load(r)
    before = load_camera_geometry(r.root, "cam1")
    out = model.toggle("cam1", r.diagnostics["cam1"].views[:3], True)
    assert len(out) == 3 and model.pending()
    assert model.decision_problem("cam1", "ana").startswith("some excluded views")
    exclusions = model.begin_resolve()
    assert exclusions == {"cam1": sorted(out)} and model.begin_resolve() is None   # one at a time
    new = resolve_geometry(None, r, exclusions)
    model.resolve_ended(new)
    after = load_camera_geometry(r.root, "cam1")
    assert not set(out) & set(after.views_used) and len(after.views_used) == len(before.views_used) - 3
    assert all(after.views_rejected[v] == "excluded by the supervisor (review)" for v in out)
    assert after.provenance["excluded_views"] == sorted(out)
    assert not np.allclose(after.K, before.K) and after.rms_px != before.rms_px
    assert model.review.diagnostics["cam1"].views == sorted(after.views_used, key=view_key) and not model.pending()
    assert review_store.load_exclusions(r.root) == {"cam1": sorted(out)}
    assert any(a.name == "geometric-review" for a in r.session.reload().artifacts)
    # the pipeline's own run keeps them out too (one rule: the stored exclusions)
    from studio.calibration.geometric.pipeline import calibrate_session

    run = calibrate_session(None, r.session, views=r.views, save=False)
    assert not set(out) & set(run.geometries["cam1"].views_used)


def test_decisions_are_recorded_read_back_and_go_pending_on_a_new_fit(review, tmp_path):
    r = _copy(review, tmp_path)
    model = GeoReviewModel()
    model.load(r)
    assert model.decision_problem("cam2", "") == "enter the reviewer's name before accepting or rejecting"
    assert "nothing to review" in model.decision_problem("cam9", "ana")
    for subject, status in (("cam2", "accepted"), ("cam3-cam4", "rejected"), (SYNC_SUBJECT, "accepted")):
        assert model.decision_problem(subject, "ana") == ""
        model.decided(save_decision(None, r.root, subject, status, "ana", f"{status} in a test", model.fit(subject)))
    again = GeoReviewModel()
    again.load(load_geometry_review(None, r.root))
    assert again.decision("cam2").status == "accepted" and again.decision("cam2").reviewer == "ana"
    assert again.decision("cam3-cam4").status == "rejected" and again.decision("cam3-cam4").note == "rejected in a test"
    assert again.decision(SYNC_SUBJECT).status == "accepted"
    state = json.loads((r.root / review_store.REVIEW_PATH).read_text())
    assert state["format"] == "studio.geometric-review" and set(state["decisions"]) == {"cam2", "cam3-cam4", "sync"}
    # thresholds saved are the ones read back
    review_store.save_thresholds(r.root, GeometryThresholds(rms_px=(0.2, 0.4)))
    assert review_store.load_thresholds(r.root).rms_px == (0.2, 0.4)
    # a re-solve makes a new fit: the camera's decision no longer applies
    again.toggle("cam2", again.review.diagnostics["cam2"].views[:1], True)
    again.resolve_ended(resolve_geometry(None, again.review, again.begin_resolve()))
    d = again.decision("cam2")
    assert d.status == "pending" and "earlier fit" in d.note
    assert again.decision(SYNC_SUBJECT).status == "accepted"   # the sync did not change


def test_a_session_without_calibration_or_sync_is_reported_not_raised(shoot, tmp_path):
    root = tmp_path / "session"
    shutil.copytree(shoot.session, root)
    r = load_geometry_review(None, root)
    assert not r.geometries and set(r.errors) == set(CAMERAS)
    assert "studio calibrate geometric" in r.errors["cam1"]
    assert any("no strobe synchronisation" in n for n in r.notes)
    (root / review_store.REVIEW_PATH).parent.mkdir(parents=True, exist_ok=True)
    (root / review_store.REVIEW_PATH).write_text("{not json")
    r = load_geometry_review(None, root)
    assert any("unreadable" in n and "default thresholds" in n for n in r.notes)
