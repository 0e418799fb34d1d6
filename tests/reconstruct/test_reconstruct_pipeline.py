"""The whole flash — four pairs, merge, fusion, mesh — on the tiny virtual rig, against its truth;
the PLY artifact; and bad input (named, skipped or flagged, the rest goes on)."""

from __future__ import annotations

import numpy as np
import pytest

from studio.reconstruct.evaluate import mesh_depth_errors
from studio.reconstruct.pipeline import ReconstructParams, Reconstructor
from studio.reconstruct.ply import PlyError, read_flash_ply, write_flash_ply
from studio.reconstruct.truth_source import TruthSource
from studio.reconstruct.stereo import StereoParams

TAKE = "neutral"


@pytest.fixture(scope="module")
def reference_results(reference_source):
    rc = Reconstructor(reference_source)
    return rc, [rc.flash(TAKE, f) for f in reference_source.flashes(TAKE)]


def test_reference_flashes_make_an_accurate_covering_mesh(reference_source, reference_results, record_property):
    rc, results = reference_results
    gt = reference_source.truth
    for res in results:
        assert res.problems == []
        assert sorted(res.pairs) == [1, 2, 3, 4]
        m = res.mesh
        assert m.n_faces > 10_000 and m.faces.max() < m.n_vertices
        me = mesh_depth_errors(gt, TAKE, res.flash, m.vertices, m.faces)
        record_property(f"flash{res.flash}", {k: me[k] for k in ("median", "p95", "coverage")})
        # tiny rig: 320 × 240, ≈ 1.3 mm per pixel on the face
        assert me["median"] < 0.6 and me["p95"] < 3.5 and me["coverage"] > 0.85, me
        # every pair overlaps another and agrees with it to well under the threshold
        assert set(res.agreement.per_pair) == {1, 2, 3, 4}
        assert max(res.agreement.per_pair.values()) < 1.5
        assert res.agreement.disagreeing == []
        # six primaries per vertex, confidence, support
        assert m.six().shape == (m.n_vertices, 6) and np.isfinite(m.six()).all()
        assert (m.clear.mean(0) > 0.05).all() and (m.filtered.mean(0) > 0.02).all()
        assert 0 <= m.confidence.min() and m.confidence.max() <= 1
        assert (m.support >= 1).mean() > 0.95 and (m.support >= 2).mean() > 0.3
        s = res.summary()
        assert s["triangles"] == m.n_faces and set(s["agreement_mm"]) == {"1", "2", "3", "4"}


def test_the_studio_matcher_beats_sgbm_through_the_same_pipeline(reference_source, reference_results):
    gt = reference_source.truth
    f = reference_source.truth.reference_flash(TAKE)
    ours = next(r for r in reference_results[1] if r.flash == f)
    base = Reconstructor(reference_source, ReconstructParams(stereo=StereoParams(method="opencv-sgbm"))).flash(TAKE, f)
    a = mesh_depth_errors(gt, TAKE, f, ours.mesh.vertices, ours.mesh.faces)
    b = mesh_depth_errors(gt, TAKE, f, base.mesh.vertices, base.mesh.faces)
    assert a["median"] < 0.8 * b["median"], (a["median"], b["median"])
    assert a["coverage"] > b["coverage"]


def test_decoded_frames_with_the_prior(decoded_source, record_property):
    """Real decoded H.264 frames; the second flash uses the first one's disparities as its prior."""
    gt = decoded_source.truth
    flashes = decoded_source.flashes(TAKE)
    assert len(flashes) >= 3
    rc = Reconstructor(decoded_source)
    first = rc.flash(TAKE, flashes[0])
    second = rc.flash(TAKE, flashes[1])
    assert all(p.disparity.stats["mode"] == "pyramid" for p in first.pairs.values())
    assert all(p.disparity.stats["mode"] == "prior" for p in second.pairs.values())
    for res in (first, second):
        me = mesh_depth_errors(gt, TAKE, res.flash, res.mesh.vertices, res.mesh.faces)
        record_property(f"flash{res.flash}", {k: me[k] for k in ("median", "p95", "coverage")})
        # the tiny rig's footage is ≈ 3× coarser than the demo's on the face: a sanity bound (the
        # demo and hd figures are the benchmark's)
        assert me["median"] < 1.6 and me["coverage"] > 0.6, me
    # a jump in the sequence drops the prior
    third = rc.flash(TAKE, flashes[-1])
    assert all(p.disparity.stats["mode"] == "pyramid" for p in third.pairs.values())


def test_the_flash_mesh_round_trips_through_ply(reference_results, tmp_path):
    res = reference_results[1][0]
    res.mesh.meta["session"] = "tiny"
    path = write_flash_ply(tmp_path / "flash.ply", res.mesh)
    back = read_flash_ply(path)
    assert back.take == TAKE and back.flash == res.flash and back.meta["session"] == "tiny"
    for name in ("vertices", "faces", "normals", "clear", "filtered", "confidence", "support"):
        assert np.array_equal(getattr(back, name), getattr(res.mesh, name)), name
    # an ordinary PLY reader (VTK) opens it: triangles, mm, the colour properties as arrays
    import pyvista as pv

    other = pv.read(path)
    assert other.n_cells == res.mesh.n_faces
    assert np.allclose(other.points, res.mesh.vertices)
    # damaged files are refused, naming the problem
    data = path.read_bytes()
    (tmp_path / "cut.ply").write_bytes(data[: len(data) // 2])
    with pytest.raises(PlyError, match="truncated"):
        read_flash_ply(tmp_path / "cut.ply")
    (tmp_path / "other.ply").write_bytes(data.replace(b"studio-reconstruction 1", b"something-else 1"))
    with pytest.raises(PlyError, match="not a studio flash mesh"):
        read_flash_ply(tmp_path / "other.ply")


class _Spoiled:
    """A source whose images of some cameras are replaced (black, blown out, half hidden)."""

    def __init__(self, inner, spoil: dict):
        self.inner, self.spoil = inner, spoil

    def cameras(self):
        return self.inner.cameras()

    def flashes(self, take):
        return self.inner.flashes(take)

    def image(self, take, flash, cam):
        img = self.inner.image(take, flash, cam)
        fn = self.spoil.get((cam, flash)) or self.spoil.get((cam, None))
        return fn(img) if fn else img


def _backdrop_right_half(img):
    out = img.copy()
    out[:, img.shape[1] // 2 - 20:] = 0.02  # the face slides out of the frame
    return out


def test_bad_input_is_named_and_the_rest_goes_on(shoot):
    src = TruthSource(shoot, images="reference")
    flashes = src.flashes(TAKE)
    spoiled = _Spoiled(src, {("cam2", None): lambda im: np.zeros_like(im),          # pair 1: black
                             ("cam3", None): lambda im: np.ones_like(im) * 1.2,     # pair 2: blown out
                             ("cam7", flashes[1]): _backdrop_right_half})           # pair 4: leaving
    rc = Reconstructor(spoiled)
    first = rc.flash(TAKE, flashes[0])
    assert any("pair 1 cam2: black frame" in p for p in first.problems)
    assert any("pair 2 cam3: blown out" in p for p in first.problems)
    assert first.pairs[1].skipped and first.pairs[2].skipped and len(first.pairs[1].cloud) == 0
    assert len(first.pairs[3].cloud) > 1000 and first.mesh.n_faces > 1000  # the rest goes on
    second = rc.flash(TAKE, flashes[1])
    assert any("pair 4 cam7: the subject leaves the view" in p for p in second.problems)
    assert not second.pairs[4].skipped and len(second.pairs[4].cloud) > 0   # flagged, still used


def test_a_pair_without_calibration_is_named(shoot):
    src = TruthSource(shoot, images="reference").without("cam6")
    res = Reconstructor(src).flash(TAKE, src.flashes(TAKE)[0])
    assert "cam6: no geometric calibration" in res.problems
    assert any(p.startswith("pair 3: no right camera") for p in res.problems)
    assert sorted(res.pairs) == [1, 2, 4] and res.mesh.n_faces > 1000


def test_a_pair_that_disagrees_is_left_out(shoot):
    """One camera's extrinsics off by 1°: its pair's surface moves, the cross-check names it and
    the mesh is made without it."""
    from dataclasses import replace

    import cv2

    src = TruthSource(shoot, images="reference")

    class Miscalibrated:
        def cameras(self):
            cams, problems = src.cameras()
            c = cams["cam8"]
            turn, _ = cv2.Rodrigues(np.array([0.0, np.radians(1.0), 0.0]))
            cams["cam8"] = replace(c, R=turn @ c.R, t=turn @ c.t)
            return cams, problems

        flashes = src.flashes
        image = src.image

    res = Reconstructor(Miscalibrated()).flash(TAKE, src.flashes(TAKE)[0])
    assert res.agreement.disagreeing == [4], res.agreement.per_pair
    assert any(p.startswith("pair 4: disagrees with every overlapping pair") for p in res.problems)
    assert res.mesh.meta["pairs"] == [1, 2, 3]


def test_the_take_step_writes_a_ply_per_flash_and_cancels_between_pairs(reference_source, tmp_path):
    import json

    from studio.engine.jobs import Cancelled, Engine
    from studio.reconstruct.steps import flash_path, parse_flash_range, reconstruct_take

    flashes = reference_source.flashes(TAKE)
    engine = Engine(max_workers=1)
    try:
        job = engine.submit(reconstruct_take, reference_source, TAKE, tmp_path, flashes[:2])
        summary = job.result(timeout=600)
        assert [e["flash"] for e in summary["flashes"]] == flashes[:2]
        for e in summary["flashes"]:
            assert read_flash_ply(flash_path(tmp_path, TAKE, e["flash"])).n_faces == e["triangles"] > 0
            assert set(e["points"]) == {"1", "2", "3", "4"} and e["seconds"]["total"] > 0
        assert json.loads((tmp_path / TAKE / "summary.json").read_text())["take"] == TAKE
        # cancel: asked while the first pair runs, honoured before the next one
        progressed = []
        job = engine.create(reconstruct_take, reference_source, TAKE, tmp_path / "c", flashes)
        job.progressed.connect(lambda f, m: (progressed.append(m), job.cancel()))
        engine.start(job)
        with pytest.raises(Cancelled):
            job.result(timeout=600)
        assert progressed and not flash_path(tmp_path / "c", TAKE, flashes[-1]).exists()
    finally:
        engine.shutdown()
    assert parse_flash_range("8:10", [7, 8, 9, 10]) == [8, 9]
    assert parse_flash_range(":8", [7, 8, 9]) == [7]
    assert parse_flash_range("9,7", [7, 8, 9]) == [9, 7]
    with pytest.raises(ValueError, match="not available"):
        parse_flash_range("3", [7, 8, 9])
    with pytest.raises(ValueError, match="A:B"):
        parse_flash_range("x:y", [7, 8, 9])
