"""The virtual shoot end to end: a real session on disk, consistent with its ground truth."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from studio.core import library
from studio.core.library import illuminant
from studio.core.primaries import SixPrimaryModel
from studio.rig import protocol as P
from studio.session import Session
from studio.session.riglog import strobe_runs, take_windows
from studio.synth.board import ChArUcoSpec
from studio.synth.render import sample_texture
from studio.synth.truth import GroundTruth

TAKE = "anger"


@pytest.fixture(scope="module")
def session(shoot):
    return Session.open(shoot.session)


@pytest.fixture(scope="module")
def truth(shoot):
    return GroundTruth(shoot.truth)


def _linear(session, truth, take, cam, k):
    """Decoded frame k of a take, linearised with the camera's true tone curve."""
    with session.video(take, cam, tone=truth.camera(cam).tone) as v:
        return v.read(k, "linear")


def test_session_on_disk(session, shoot):
    m = session.manifest
    assert [c.id for c in m.rig.cameras] == [f"cam{i}" for i in range(1, 9)]
    assert {k: (a.id, b.id, b.filter) for k, (a, b) in m.rig.pairs().items()}[3] == ("cam5", "cam6", library.DEFAULT_FILTER)
    assert [t.name for t in m.takes] == ["anger"]
    assert {c.chart for c in m.calibration.charts} == {"colorchecker24", "sg140"}
    assert sorted(b.pair for b in m.calibration.boards) == [0, 1, 2, 3, 4]   # 0: the rig-wide sweep
    assert len(m.calibration.multispectral[0].images) == 33 * 3
    # every video decodes to the manifest's frame count and resolution
    assert session.verify_videos() == []
    tl = {c.id: GroundTruth(shoot.truth).timeline(TAKE, c.id).frames for c in m.rig.cameras}
    assert all(v.frames == tl[c] for c, v in m.take(TAKE).videos.items())
    # 8 flashes inside a recording that starts and ends dark: more frames than flashes
    assert len(GroundTruth(shoot.truth).flash_times(TAKE)) == 8 and min(tl.values()) > 8
    with session.video(TAKE, "cam1") as v:
        assert v.resolution == (320, 240) and len(v) == tl["cam1"]
        assert np.allclose(np.diff(v.timestamps), 1001 / 30000)
    # the multispectral images are real 16-bit PNGs with 12-bit content
    img = cv2.imread(str(session.path(m.calibration.multispectral[0].images[50].path)), cv2.IMREAD_UNCHANGED)
    assert img.dtype == np.uint16 and img.shape == (120, 160) and img.max() <= 4095 * 16 and img.max() > 2000
    # the ground truth is beside the session, not inside it
    assert not (shoot.session / "truth").exists() and (shoot.truth / "truth.json").exists()


def test_rig_log_is_a_real_rig_log(session):
    records = session.rig_log()
    kinds = {r["kind"] for r in records}
    assert {"tx", "rx", "state", "take", "note"} <= kinds
    for r in records:
        assert set(r) >= {"t", "mono", "kind"}
        if r["kind"] == "tx":  # requests carry valid CRCs where the protocol requires them
            body, _, crc = r["line"].partition("*")
            assert crc and int(crc, 16) == P.crc8(body.encode())
        if r["kind"] == "rx":  # logged without the CRC, as the rig client logs them
            msg = P.parse_line(P.frame(r["line"]))
            assert isinstance(msg, P.Event) == (r["type"] == "event")
    windows = take_windows(records)
    t = session.manifest.take(TAKE)
    assert windows[TAKE] == pytest.approx((t.start, t.stop), abs=1e-5)
    runs = strobe_runs(records)
    # every recording (2 charts, 4 pair boards + the rig-wide board, the take): its strobe run and
    # four one-flash sync marks
    assert len([r for r in runs if r.pulses > 1]) == 2 + 5 + 1
    assert len([r for r in runs if r.pulses == 1]) == 4 * (2 + 5 + 1)
    assert all(r.period_ns == runs[0].period_ns for r in runs) and 33_000_000 < runs[0].period_ns < 33_500_000
    # times are ordered and the watchdog heartbeat never lapses (STATUS at least every 2 s)
    ts = [r["t"] for r in records]
    assert ts == sorted(ts)
    tx = [r["t"] for r in records if r["kind"] == "tx"]
    assert max(np.diff(tx)) < 2.0
    assert not [r for r in records if r.get("name") == "WDOG"]


def test_truth_is_complete(truth):
    take = truth.recordings[TAKE]
    n_flash = len(take["flash_times"])
    verts = truth.vertices(TAKE)
    mesh = truth.mesh()
    assert verts.shape == (n_flash, mesh.n_vertices, 3) and mesh.n_faces >= 50_000
    assert truth.depth(TAKE, "cam4", n_flash - 1).shape == (240, 320)
    cam = truth.camera("cam2")
    assert cam.filter_name == library.DEFAULT_FILTER and cam.response.shape == (33, 3)
    assert cam.response[:5, 2].max() < 0.05  # the long-pass filter removes the deep blue
    offsets = [truth.timeline(TAKE, f"cam{i}").start for i in range(1, 9)]
    assert np.ptp(offsets) > 0.01  # cameras start at different times: sync is the pipeline's job
    h_start = truth.hemoglobin(TAKE, 0)
    h_end = truth.hemoglobin(TAKE, n_flash - 1)
    cheeks = truth.regions()["cheeks"] > 0.8
    assert h_end[cheeks].mean() > h_start[cheeks].mean() + 0.001  # anger flushes the cheeks


def test_gt_vertices_land_on_matching_content_in_both_cameras(session, truth):
    """A ground-truth vertex projected into both cameras of a pair hits the same skin."""
    f = truth.reference_flash(TAKE)
    verts = truth.vertices(TAKE)[f]
    mesh = truth.mesh()
    normals = mesh.normals(verts)
    for pair in (1, 3):
        left, right = truth.pair(pair)
        ref_l, ref_r = truth.reference(TAKE, left.id), truth.reference(TAKE, right.id)
        pts = []
        for cam, ref in ((left, ref_l), (right, ref_r)):
            px, z = cam.project(verts)
            ok = (px[:, 0] > 6) & (px[:, 0] < cam.width - 7) & (px[:, 1] > 6) & (px[:, 1] < cam.height - 7)
            ij = np.round(px).astype(int).clip(0, [cam.width - 1, cam.height - 1])
            d = ref["depth"][ij[:, 1], ij[:, 0]]
            facing = np.einsum("ij,ij->i", normals, cam.centre[None] - verts) > 0.5 * np.linalg.norm(
                cam.centre[None] - verts, axis=1)
            visible = ok & facing & (d > 0) & (np.abs(d - z) < 1.0)  # the depth map agrees: not occluded
            pts.append((px, visible))
        both = pts[0][1] & pts[1][1]
        assert both.sum() > 2000
        idx = np.flatnonzero(both)[::7]
        # normalised cross-correlation of 7×7 green patches around the projections, in the
        # composited (global-shutter) reference images and in the decoded videos
        def patches(img, px):
            g = img if img.ndim == 2 else img[..., 1]
            out = []
            for x, y in np.round(px[idx]).astype(int):
                p = g[y - 3:y + 4, x - 3:x + 4].astype(np.float64)
                out.append((p - p.mean()) / (p.std() + 1e-9))
            return np.array(out)
        a, b = patches(ref_l["G"], pts[0][0]), patches(ref_r["G"], pts[1][0])
        ncc = (a * b).mean(axis=(1, 2))
        shifted = (a * patches(ref_r["G"], pts[1][0] + [4, 0])).mean(axis=(1, 2))
        assert np.median(ncc) > 0.85, (pair, np.median(ncc))
        assert np.median(ncc) > np.median(shifted) + 0.3
        # sub-pixel consistency: the projected depth equals the ground-truth depth map
        px, z = left.project(verts[idx])
        d = cv2.remap(ref_l["depth"], px[:, 0:1].astype(np.float32), px[:, 1:2].astype(np.float32),
                      cv2.INTER_LINEAR)[:, 0]
        good = d > 0
        assert np.median(np.abs(d[good] - z[good])) < 0.1


def _flash_part(session, truth, cam, which_flash=0, subtract_neighbours=True):
    """Flash f as recorded over its frames: Σ_k (frame_k − neighbours' parts) — and the truth."""
    tl = truth.timeline(TAKE, cam)
    times = truth.flash_times(TAKE)
    f = truth.reference_flash(TAKE) + which_flash
    w = truth.flash_width(TAKE)
    ref = truth.reference(TAKE, cam)
    full = np.stack([ref["R"], ref["G"], ref["B"]], -1)
    prev = truth.reference(TAKE, cam, "prev")
    nxt = truth.reference(TAKE, cam, "next")
    neighbours = {f - 1: np.stack([prev["R"], prev["G"], prev["B"]], -1),
                  f + 1: np.stack([nxt["R"], nxt["G"], nxt["B"]], -1)}
    frames = [k for k in tl.frames_touched(times[f], w) if tl.weights(k, times[f], w).any()]
    part = np.zeros_like(full)
    coverage = np.zeros(tl.rows)
    for k in frames:
        lin = _linear(session, truth, TAKE, cam, k)
        for g, img in neighbours.items() if subtract_neighbours else ():
            lin = lin - tl.weights(k, times[g], w)[:, None, None] * img
        part += lin
        coverage += tl.weights(k, times[f], w)
    return frames, part, full, coverage


def test_strobe_split_halves_sum_to_the_full_exposure(session, truth):
    """The two partial exposures of one flash (rolling shutter), in linear space, sum to it."""
    split_seen = 0
    for cam in ("cam1", "cam4", "cam6", "cam7"):
        frames, part, full, coverage = _flash_part(session, truth, cam)
        np.testing.assert_allclose(coverage, 1.0, atol=1e-6)  # every row got the whole flash once
        tl = truth.timeline(TAKE, cam)
        tf = truth.flash_times(TAKE)[truth.reference_flash(TAKE)]
        wk = tl.weights(frames[0], tf, truth.flash_width(TAKE))
        ramp = (wk > 0.2) & (wk < 0.8)
        if len(frames) == 2 and ramp.sum() >= 3:  # split inside the rows (not at the frame's edge)
            split_seen += 1
            # the test has power: in the ramp rows, where both frames hold part of the flash,
            # the frames alone (without removing the neighbouring flashes' parts) do not sum to it
            _, naive, _, _ = _flash_part(session, truth, cam, subtract_neighbours=False)
            face_rows = full[ramp][..., 1] > 0.08
            assert np.abs(naive[ramp] - full[ramp])[face_rows].mean() > 5 * np.abs(part[ramp] - full[ramp])[face_rows].mean()
        err = part - full
        face = full[..., 1] > 0.08
        assert abs(err[face].mean()) < 0.004, cam
        assert np.sqrt((err[face] ** 2).mean()) < 0.03, cam
    assert split_seen >= 2  # most cameras see the reference flash split over two frames


def test_rendered_pixel_equals_the_six_primary_model(session, truth):
    """A recorded skin pixel = gains · six-primary model of the true maps, within noise."""
    maps = truth.maps()
    regions = truth.regions()
    f = truth.reference_flash(TAKE)
    hb = truth.hemoglobin(TAKE, f)
    light = illuminant(truth.data["rig"]["illuminant"])
    for pair in (2, 4):
        left, right = truth.pair(pair)
        model = SixPrimaryModel(left.response, right.response, light)
        for cam, channels in ((left, slice(0, 3)), (right, slice(3, 6))):
            ref = truth.reference(TAKE, cam.id)
            _, part, full, _ = _flash_part(session, truth, cam.id)
            uv = np.stack([ref["u"], ref["v"]], -1).reshape(-1, 2)
            inner = cv2.erode((ref["depth"] > 0).astype(np.uint8), np.ones((7, 7), np.uint8)) > 0
            sample = lambda a: sample_texture(a, uv)[:, 0].reshape(ref["u"].shape)  # noqa: E731
            skin = (sample(regions["skin"]) > 0.99) & (sample(regions["nostrils"]) < 0.01) & (
                sample(regions["brows"]) < 0.01) & (sample(regions["lips"]) < 0.01) & inner
            pix = model.render(sample(maps["melanin"])[skin], sample(hb)[skin],
                               ref["wd"][skin] * sample(maps["detail"])[skin], ref["ws"][skin])[:, channels]
            expected = pix * cam.gains
            # the noise-free global-shutter render matches the model (texture prefiltering and
            # the lens blur spread detail, so compare 3×3-pixel means via a box filter)
            def box(img):
                return cv2.blur(img.astype(np.float32), (3, 3))
            exp_img = np.zeros_like(full)
            exp_img[skin] = expected
            wts = box(skin.astype(np.float32))
            ok = wts > 0.99
            exp_mean = box(exp_img)[ok]
            rel_ref = (box(full)[ok] - exp_mean) / exp_mean
            assert np.median(np.abs(rel_ref)) < 0.02, (cam.id, np.median(np.abs(rel_ref)))
            # and the recorded video (noise, 12-bit ADC, tone curve, 8 bits, H.264) agrees with it
            rel_vid = (box(part)[ok] - exp_mean) / exp_mean
            assert abs(np.median(rel_vid)) < 0.025, (cam.id, np.median(rel_vid))  # H.264 bias ≲ 1.5 %
            assert np.median(np.abs(rel_vid)) < 0.05, (cam.id, np.median(np.abs(rel_vid)))
            # channels are not interchangeable: a wrong model (other camera's) is clearly worse
            wrong = model.render(sample(maps["melanin"])[skin], sample(hb)[skin],
                                 ref["wd"][skin] * sample(maps["detail"])[skin],
                                 ref["ws"][skin])[:, slice(3, 6) if channels.start == 0 else slice(0, 3)]
            exp_img[skin] = wrong * cam.gains
            rel_wrong = (box(full)[ok] - box(exp_img)[ok]) / box(exp_img)[ok]
            assert np.median(np.abs(rel_wrong)) > 2 * np.median(np.abs(rel_ref))


def test_charuco_board_detected_where_the_truth_says(session, truth):
    """Real OpenCV ChArUco detection on the decoded board videos lands on the true corners."""
    m = session.manifest
    spec = ChArUcoSpec(**{k: v for k, v in m.calibration.boards[0].board.items() if k != "type"})
    detector = cv2.aruco.CharucoDetector(spec.cv_board())
    errors, n_frames = [], 0
    for board in m.calibration.boards[:2]:
        rec = f"calibration-board-pair{board.pair}"
        times = truth.flash_times(rec)
        w = truth.flash_width(rec)
        corners_local = spec.corners_local()
        from studio.synth.planar import PlanarTarget
        target = PlanarTarget(spec.width_mm, spec.height_mm)
        for cam_id, video in board.videos.items():
            cam, tl = truth.camera(cam_id), truth.timeline(rec, cam_id)
            with _reader(session, video.path) as v:
                for k in range(0, video.frames, 2):
                    gray = cv2.cvtColor(v.read(k), cv2.COLOR_RGB2GRAY)
                    cc, ids, _, _ = detector.detectBoard(gray)
                    if ids is None:
                        continue
                    n_frames += 1
                    # each detected corner belongs to the flash that exposed its row
                    for (x, y), cid in zip(cc.reshape(-1, 2), ids.ravel()):
                        row = int(round(y))
                        ws = [(tl.weights(k, tf, w)[row], fi) for fi, tf in enumerate(times)
                              if tl.weights(k, tf, w)[min(max(row, 0), tl.rows - 1)] > 0]
                        if len(ws) != 1 or ws[0][0] < 0.999:
                            continue  # in a ramp band: two flashes mixed
                        fi = ws[0][1]
                        pose = truth.board_pose(rec, fi)
                        gt, _ = cam.project(target.world(pose, corners_local[cid:cid + 1]))
                        errors.append(np.hypot(*(gt[0] - (x, y))))
    errors = np.array(errors)
    assert n_frames >= 10 and errors.size > 150
    assert np.median(errors) < 0.2 and np.percentile(errors, 90) < 0.5, (np.median(errors), np.percentile(errors, 90))


def _reader(session, rel):
    from studio.session import VideoReader
    return VideoReader(session.path(rel))


def test_manifest_json_is_plain(shoot):
    data = json.loads((shoot.session / "session.json").read_text())
    assert data["format"] == "studio.session" and data["schema_version"] == 1
    assert data["source"]["kind"] == "synthetic" and data["source"]["seed"] == 3
