"""Geometric calibration of the tiny virtual session against its truth (conftest: ``geo_calibrated``
is the session after ``studio calibrate geometric --json``).

At 320 × 240 with ≈ 20 views of 20 corners per camera the focal length is known to ≈ 0.4 % (1σ)
— the issue's targets (0.1 %, 0.02°, 0.1 mm) are for the full-resolution rig and are measured by
benchmarks/bench_geometric.py; here every estimate must agree with the truth within its own
stated uncertainty, and the uncertainty must fall as views are added.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from calibration_figures import FIGURES
from geometric_truth import rotation_deg, true_corners, true_rig_pose

from studio.calibration.geometric import load_rig_geometry
from studio.calibration.geometric.intrinsics import MODELS, _fit, calibrate_detections

CAMERAS = tuple(f"cam{i}" for i in range(1, 9))


@pytest.fixture(scope="module")
def views(geo_views):
    return geo_views


@pytest.fixture(scope="module")
def rig(geo_calibrated):
    session, report = geo_calibrated
    return load_rig_geometry(session), report


def test_corners_match_the_true_projection_filtered_cameras_too(views, truth):
    """Sub-pixel corners: median error vs the true projection ≤ 0.2 px on every camera, the
    filtered (right, even-numbered) cameras as reliable as the clear ones."""
    found, medians = {}, {}
    for cam in CAMERAS:
        errs, n = [], 0
        for name, d in views.detections[cam].items():
            if not d.ok:
                continue
            rec, flash = name.rsplit(":", 1)
            errs.append(np.linalg.norm(d.image_points - true_corners(truth, rec, int(flash), cam, d.ids), axis=1))
            n += 1
        e = np.concatenate(errs)
        medians[cam], found[cam] = float(np.median(e)), n
        assert medians[cam] <= 0.2, (cam, medians[cam])
        assert np.percentile(e, 99) <= 1.0, (cam, np.percentile(e, 99))
    clear = [found[c] for c in CAMERAS[0::2]]
    filtered = [found[c] for c in CAMERAS[1::2]]
    assert min(filtered) >= 0.8 * np.mean(clear), (found,)
    FIGURES["geometric: corner error median px per camera"] = {c: round(v, 3) for c, v in medians.items()}
    FIGURES["geometric: views with ≥ 8 corners per camera"] = found


def test_intrinsics_agree_with_the_truth_within_their_uncertainty(rig, truth):
    geo, _ = rig
    rel = {}
    for cam in CAMERAS:
        g, t = geo[cam], truth.camera(cam)
        assert g.rms_px <= 0.2, (cam, g.rms_px)
        for name, (i, j) in {"fx": (0, 0), "fy": (1, 1), "cx": (0, 2), "cy": (1, 2)}.items():
            err = g.K[i, j] - t.K[i, j]
            assert abs(err) <= 4 * g.sigma[name] + 0.05, (cam, name, err, g.sigma[name])
        rel[cam] = (g.K[0, 0] / t.K[0, 0] - 1) * 100
        assert abs(rel[cam]) < 1.5, (cam, rel[cam])
    FIGURES["geometric: focal error % per camera (tiny)"] = {c: round(v, 3) for c, v in rel.items()}


def test_model_chosen_on_held_out_views_has_fewer_terms_than_training_rms_would_pick(rig, views):
    """A free k3 always lowers the training RMS; the held-out choice does not take it."""
    geo, _ = rig
    for cam in CAMERAS:
        g = geo[cam]
        chosen = g.provenance["distortion_model"]
        assert len(MODELS[chosen][0]) < len(MODELS["k1k2p1p2k3"][0]), (cam, chosen)
        held = {m: g.residuals[f"heldout_{m}_px"] for m in MODELS}
        assert held[chosen] <= min(held.values()) * 1.02
        used = [views.detections[cam][v] for v in g.views_used]
        train = {m: _fit(used, g.size, m, g.K)[0] for m in (chosen, "k1k2p1p2k3")}
        assert train["k1k2p1p2k3"] < train[chosen], (cam, train)


def test_focal_uncertainty_falls_as_views_are_added(views):
    for cam in ("cam1", "cam6"):
        dets = [d for d in views.detections[cam].values() if d.ok]
        half = calibrate_detections(dets[::2], (320, 240), camera=cam, models=("k1",))
        full = calibrate_detections(dets, (320, 240), camera=cam, models=("k1",))
        assert full.sigma["fx"] < 0.85 * half.sigma["fx"], (cam, half.sigma["fx"], full.sigma["fx"])


def test_rig_poses_and_pairs_against_the_truth(rig, truth):
    geo, report = rig
    ref = geo["cam1"].provenance["reference_camera"]
    assert ref == "cam1" and "millimetres" in geo["cam2"].provenance["rig_frame"]
    rot, trans = {}, {}
    for cam in CAMERAS:
        R, t = true_rig_pose(truth, cam, ref)
        g = geo[cam]
        rot[cam] = rotation_deg(g.R, R)
        trans[cam] = float(np.linalg.norm(g.t - t))
        # within the joint adjustment's own 1σ (norms of the rotation-vector and translation σ)
        sig_r = np.degrees(np.sqrt(sum(g.sigma[k] ** 2 for k in ("rx", "ry", "rz"))))
        sig_t = np.sqrt(sum(g.sigma[k] ** 2 for k in ("tx", "ty", "tz")))
        assert rot[cam] <= 4 * sig_r + 0.02 and trans[cam] <= 4 * sig_t + 0.2, (cam, rot[cam], sig_r, trans[cam], sig_t)
        assert rot[cam] < 1.0 and trans[cam] < 15.0, (cam, rot[cam], trans[cam])
    pairs = {}
    for k in (1, 2, 3, 4):
        a, b = f"cam{2 * k - 1}", f"cam{2 * k}"
        base = np.linalg.norm(geo[a].centre - geo[b].centre)
        base_true = np.linalg.norm(truth.camera(a).centre - truth.camera(b).centre)
        rel = rotation_deg(geo[b].R @ geo[a].R.T, truth.camera(b).R @ truth.camera(a).R.T)
        pairs[k] = (round(float(base - base_true), 3), round(rel, 4))
        assert abs(base - base_true) < 1.5 and rel < 1.0, (k, base, base_true, rel)
        row = next(p for p in report["pairs"] if p["pair"] == f"{a}-{b}")
        assert row["triangulation_rms_mm"] < 2.0 and row["views"] >= 8
    FIGURES["geometric: rotation error deg / translation error mm per camera (tiny)"] = {
        c: (round(rot[c], 3), round(trans[c], 2)) for c in CAMERAS}
    FIGURES["geometric: per pair baseline error mm, relative rotation error deg (tiny)"] = pairs


def test_cli_json_and_the_store_agree(rig, geo_calibrated):
    geo, report = rig
    session, _ = geo_calibrated
    assert report["rig_frame"].startswith("camera cam1")
    for row in report["cameras"]:
        assert row["status"] == "calibrated"
        g = geo[row["camera"]]
        np.testing.assert_allclose(row["K"], g.K)
        np.testing.assert_allclose(row["R"], g.R)
        np.testing.assert_allclose(row["t"], g.t)
        assert len(row["dist"]) == g.dist.size and row["views_used"] == len(g.views_used)
        assert all(isinstance(r, str) and r for r in g.views_rejected.values())
    kinds = {a.name: a.kind for a in session.manifest.artifacts}
    assert all(kinds[f"geometric-{c}"] == "geometric-calibration" for c in CAMERAS)
    stored = json.loads(session.path("calibration/geometric/cam3.json").read_text())
    assert stored["provenance"]["opencv"].startswith("5.")
