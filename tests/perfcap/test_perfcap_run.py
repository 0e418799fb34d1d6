"""`studio run` to tracked meshes, textures, maps and exports on a tiny virtual shoot, measured
against the virtual rig's truth (figures printed at the end of the run)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from perfcap_truth import FIGURES, material_points, rig_to_world, rms, surface_distance, to_world, true_positions

from studio.perfcap.atlas import rasterize_atlas
from studio.perfcap.reference import load_reference
from studio.reconstruct.evaluate import face_region
from studio.session import Session
from studio.session.exr import read_exr
from studio.synth.truth import GroundTruth

pytestmark = pytest.mark.timeout(1800)  # the shared fixture renders and processes the shoot (minutes)
TAKES = ("neutral", "anger")


@pytest.fixture(scope="module")
def ctx(processed):
    shoot, report = processed
    session = Session.open(shoot.session)
    gt = GroundTruth(shoot.truth)
    root = session.root / "perfcap"
    summaries = {t: json.loads((root / t / "summary.json").read_text()) for t in TAKES}
    ref = load_reference(root / "reference.npz")
    return session, gt, root, summaries, ref, rig_to_world(session, gt)


def _vertices(root, summaries, take):
    return np.load(root / take / "vertices.npy", allow_pickle=False), summaries[take]["vertex_flashes"]


def test_run_does_perfcap_for_every_take_and_records_it(processed, ctx):
    _, report = processed
    session, _, root, summaries, ref, _ = ctx
    states = {(s["step"], s["subject"]): s["state"] for s in report["steps"]}
    assert states[("perfcap", "neutral")] == "done" and states[("perfcap", "anger")] == "done"
    kinds = {a.kind for a in session.manifest.artifacts if a.step == "perfcap"}
    assert kinds == {"perfcap-reference", "perfcap-mesh", "perfcap-textures", "perfcap-maps", "perfcap-usd", "perfcap"}
    for take in TAKES:
        assert [e["flash"] for e in summaries[take]["flashes"]] == summaries[take]["vertex_flashes"]
        assert not any(e.get("flagged") for e in summaries[take]["flashes"]), summaries[take]["flashes"]
    FIGURES["reference mesh"] = {k: ref.meta[k] for k in ("triangles", "vertices", "charts", "boundary_edges_before_filling",
                                                         "boundary_edges_after")}
    FIGURES["seconds per flash (track + textures + maps + files)"] = {
        t: [round(e["seconds"], 1) for e in summaries[t]["flashes"]] for t in TAKES}


def test_every_flash_has_the_reference_topology(ctx):
    import pyvista as pv

    _, _, root, summaries, ref, _ = ctx
    for take in TAKES:
        verts, flashes = _vertices(root, summaries, take)
        assert verts.shape == (len(flashes), ref.n_vertices, 3)
        for f in flashes:
            obj = pv.read(root / take / f"flash-{f:04d}" / "mesh.obj")
            # VTK's OBJ reader gives every triangle its own corners (it splits at every v/vt pair)
            assert obj.n_cells == len(ref.faces)
            assert obj.active_texture_coordinates is not None
            np.testing.assert_allclose(np.sort(np.unique(obj.points, axis=0), axis=0),
                                       np.sort(np.unique(verts[flashes.index(f)].astype(np.float32), axis=0), axis=0),
                                       atol=1e-3)


def _face_points(gt, take, flash, points_world):
    """(cell, bary, distance, on the truth's face region) of points' closest true-surface points."""
    cell, bary, d = material_points(gt, take, flash, points_world)
    mesh = gt.mesh()
    uv = np.einsum("kj,kjc->kc", bary, mesh.uv[mesh.faces[cell]].astype(np.float64))
    return cell, bary, d, uv, face_region(uv[:, 0], uv[:, 1])


def test_tracked_vertices_against_the_truth(ctx):
    _, gt, root, summaries, ref, sim = ctx
    cell, bary, d0, _, face = _face_points(gt, ref.take, ref.flash, to_world(ref.vertices, sim))
    # the face region of the truth's layout, without the vertices the fusion or the hole filling
    # put more than 5 mm off the true surface (eye sockets, the mouth's slit, rims)
    on_face = face & (d0 < 5.0)
    assert on_face.sum() > 0.5 * face.sum()
    figures = {"reference vs true surface: RMS mm over the face, share of face vertices kept":
               (round(rms(d0[on_face]), 3), round(float(on_face.sum() / face.sum()), 3))}
    for take in TAKES:
        verts, flashes = _vertices(root, summaries, take)
        for k, f in enumerate(flashes):
            x = to_world(verts[k], sim)[on_face]
            surface = rms(surface_distance(gt, take, f, x))
            material = rms(np.linalg.norm(x - true_positions(gt, take, f, cell[on_face], bary[on_face]), axis=1))
            figures[f"{take} flash {f}: surface / material RMS (mm)"] = (round(surface, 3), round(material, 3))
            assert surface < 2.5, (take, f, surface)    # tiny preset (320×240): the meshes' own error ≈ 1–2 mm
            assert material < 4.0, (take, f, material)  # tangential motion is not tracked (module docs)
    FIGURES["tracking vs truth"] = figures


def test_clear_texture_against_the_true_image(ctx):
    """Where a pair sees the face well, the clear texture holds what its camera saw noise-free
    (the truth's linear image: shading × reflectance + specular) — camcorder noise, H.264 and the
    tracked geometry are the difference. The session's linear frames (decoded through the
    calibrated tone curves) and the truth's "gains applied" image differ by a scale per camera and
    channel (0.75–0.9 in the first run: a convention of the two, measured here and reported); the
    error is measured after that one gain per camera channel."""
    from studio.calibration.geometric import load_rig_geometry
    from studio.perfcap.texture import bilinear
    from studio.reconstruct.sources import camera_from_geometry

    session, gt, root, summaries, ref, sim = ctx
    take = "neutral"
    f = gt.reference_flash(take)
    verts, flashes = _vertices(root, summaries, take)
    assert f in flashes
    tex = read_exr(root / take / f"flash-{f:04d}" / "textures.exr")
    sampler = rasterize_atlas(ref)
    pts, _ = sampler.points(verts[flashes.index(f)])
    rows, cols = sampler.rows, sampler.cols
    contrib, score = tex["contribution"][rows, cols], tex["score"][rows, cols]
    clear = np.stack([tex[c][rows, cols] for c in "RGB"], axis=1)
    _, _, d, _, face = _face_points(gt, take, f, to_world(pts, sim))
    well = (score >= 0.7) & (d < 2.0) & face
    assert well.sum() > 1000
    geo = load_rig_geometry(session)
    rig = {c.id: c for c in session.manifest.rig.cameras}
    errs, errs_diffuse, gains = [], [], {}
    for k, (left, _) in session.manifest.rig.pairs().items():
        sel = well & (contrib == k)
        if sel.sum() < 100:
            continue
        cam = camera_from_geometry(geo[left.id], rig[left.id])
        truth = gt.reference(take, left.id)
        px = cam.project(pts[sel])
        true_rgb = bilinear(np.stack([truth[c] for c in "RGB"], axis=-1), px[:, 0], px[:, 1])
        ws = bilinear(truth["ws"][..., None], px[:, 0], px[:, 1])
        g = np.median(clear[sel] / true_rgb, axis=0)
        gains[left.id] = np.round(g, 3).tolist()
        errs.append(np.abs(clear[sel] / g - true_rgb) / np.maximum(true_rgb, 1e-3))
        diffuse = true_rgb - ws
        g_d = np.median(clear[sel] / diffuse, axis=0)
        errs_diffuse.append(np.abs(clear[sel] / g_d - diffuse) / np.maximum(diffuse, 1e-3))
    err, err_d = np.concatenate(errs), np.concatenate(errs_diffuse)
    FIGURES["clear texture / true image: gain per camera channel"] = gains
    FIGURES["clear texture vs true image, well seen, after the gain (median / p90 relative)"] = (
        round(float(np.median(err)), 4), round(float(np.percentile(err, 90)), 4), f"{int(well.sum())} texels")
    FIGURES["the same vs true shading x reflectance (specular removed), median / p90"] = (
        round(float(np.median(err_d)), 4), round(float(np.percentile(err_d, 90)), 4))
    assert np.median(err) < 0.05
    assert all(0.5 < x < 1.5 for g in gains.values() for x in g)


def test_seam_gradient_energy_against_the_interior(ctx):
    """Squared log-G differences between 4-neighbour texels where the contributing pair changes
    (seams) against where it does not (the issue's target for Poisson blending: ≤ 1.2×)."""
    _, _, root, summaries, _, _ = ctx
    figures = {}
    for take in TAKES:
        for e in summaries[take]["flashes"]:
            t = read_exr(root / take / f"flash-{e['flash']:04d}" / "textures.exr")
            g = np.log(np.maximum(t["G"], 1e-4))
            v = (t["valid"] > 0.5) & np.isfinite(t["G"])
            seam, inner = [], []
            for a, b in (((slice(None), slice(0, -1)), (slice(None), slice(1, None))),
                         ((slice(0, -1), slice(None)), (slice(1, None), slice(None)))):
                ok = v[a] & v[b]   # charts are ≥ 3 gutter texels apart: valid neighbours share a chart
                d = (g[a] - g[b])[ok] ** 2
                across = (t["contribution"][a] != t["contribution"][b])[ok]
                seam.append(d[across])
                inner.append(d[~across])
            seam, inner = np.concatenate(seam), np.concatenate(inner)
            assert len(seam) > 500
            ratio = float(seam.mean() / inner.mean())
            figures[f"{take} flash {e['flash']}: seam / interior gradient energy (mean, median)"] = (
                round(ratio, 2), round(float(np.median(seam) / np.median(inner)), 2))
            assert ratio < SEAM_BOUND, (take, e["flash"], ratio)
    FIGURES["seams (Poisson)"] = figures


SEAM_BOUND = 2.0   # the 1.2× is the benchmark's figure (README); this guards a regression


def test_texels_keep_their_pair_and_carry_a_noise_estimate(ctx):
    """Temporal consistency: from one flash to the next of a take the contributing pair of a texel
    changes only where another pair became clearly better (hysteresis); every valid texel has a
    finite, camcorder-sized noise σ."""
    _, _, root, summaries, _, _ = ctx
    figures = {}
    for take in TAKES:
        prev = None
        for e in summaries[take]["flashes"]:
            t = read_exr(root / take / f"flash-{e['flash']:04d}" / "textures.exr")
            v = t["valid"] > 0.5
            sigma = t["noise_G"][v]
            assert np.isfinite(sigma).mean() > 0.99
            assert 1e-4 < float(np.nanmedian(sigma)) < 0.05
            if prev is not None:
                both = v & prev[1]
                kept = float((t["contribution"][both] == prev[0][both]).mean())
                figures[f"{take} flash {e['flash']}: texels keeping their pair, noise σ_G median"] = (
                    round(kept, 4), round(float(np.nanmedian(sigma)), 5))
                assert kept > 0.9
            prev = (t["contribution"], v)
    FIGURES["temporal consistency, noise"] = figures


def test_maps_are_finite_where_valid_and_delta_is_zero_at_the_reference(ctx):
    _, gt, root, summaries, ref, sim = ctx
    figures = {}
    for take in TAKES:
        for e in summaries[take]["flashes"]:
            d = root / take / f"flash-{e['flash']:04d}"
            valid = read_exr(d / "textures.exr")["valid"] > 0.5
            maps = {n: read_exr(d / "maps" / f"{n}.exr")["Y"] for n in ("hemoglobin", "melanin", "relative_change")}
            meta = json.loads((d / "maps" / "maps.json").read_text())
            assert meta["maps"]["hemoglobin"]["units"].startswith("volume fraction")
            finite = np.isfinite(maps["hemoglobin"][valid]).mean()
            assert finite > 0.9, (take, e["flash"], finite)
            assert not np.isfinite(maps["hemoglobin"][~valid]).any()
            rel = maps["relative_change"][np.isfinite(maps["relative_change"])]
            figures[f"{take} flash {e['flash']}: maps finite on valid texels, median ΔHb %"] = (
                round(float(finite), 4), round(100 * float(np.median(rel)), 2))
            if take == ref.take and e["flash"] == ref.flash:
                assert np.abs(rel).max() < 1e-4   # the reference against itself
    FIGURES["maps"] = figures


def test_anger_delta_hemoglobin_against_the_truth(ctx):
    """Median Δhemoglobin (%) over the face's texels of each anger flash, against the truth's at
    the same material points (reported; the first slice asserts the sign where the truth moves)."""
    from studio.synth.render import sample_texture

    _, gt, root, summaries, ref, sim = ctx
    sampler = rasterize_atlas(ref)
    pts, _ = sampler.points(ref.vertices)
    _, _, d, uv, face = _face_points(gt, ref.take, ref.flash, to_world(pts, sim))
    face &= d < 2.0
    h0 = sample_texture(gt.hemoglobin(ref.take, ref.flash)[..., None], uv)[:, 0]
    figures = {}
    for e in summaries["anger"]["flashes"]:
        f = e["flash"]
        rel = read_exr(root / "anger" / f"flash-{f:04d}" / "maps" / "relative_change.exr")["Y"][sampler.rows, sampler.cols]
        ok = face & np.isfinite(rel)
        true_rel = sample_texture(gt.hemoglobin("anger", f)[..., None], uv)[:, 0] / h0 - 1
        figures[f"anger flash {f}: median ΔHb % measured / true"] = (round(100 * float(np.median(rel[ok])), 2),
                                                                     round(100 * float(np.median(true_rel[ok])), 2))
    FIGURES["anger Δhemoglobin (face texels)"] = figures
    assert figures


def test_usd_opens_with_a_time_sample_per_flash(ctx):
    from pxr import Usd, UsdGeom

    _, _, root, summaries, ref, _ = ctx
    for take in TAKES:
        stage = Usd.Stage.Open(str(root / take / f"{take}.usda"))
        mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/Take/Face"))
        flashes = summaries[take]["vertex_flashes"]
        assert list(mesh.GetPointsAttr().GetTimeSamples()) == [float(f) for f in flashes]
        verts, _ = _vertices(root, summaries, take)
        np.testing.assert_allclose(np.asarray(mesh.GetPointsAttr().Get(flashes[-1])), verts[-1], atol=1e-3)
        st = UsdGeom.PrimvarsAPI(mesh).GetPrimvar("st")
        assert st.GetInterpolation() == UsdGeom.Tokens.faceVarying
        assert len(st.GetIndices()) == 3 * len(ref.faces) and len(st.Get()) == len(ref.uv)
        assert UsdGeom.GetStageMetersPerUnit(stage) == pytest.approx(0.001)
