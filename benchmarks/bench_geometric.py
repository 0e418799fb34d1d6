"""Geometric calibration of the virtual rig against its truth, beside the plain OpenCV recipe, in
the same run on the same detected corners (issue 9 §2 targets).

Renders the preset's board sweeps (each pair's, and the rig-wide one) with a one-frame take
(``--keep DIR`` keeps and reuses it), synchronises the board recordings, detects the corners once
(:func:`studio.calibration.geometric.pipeline.detect_session`) and solves them twice:

- **studio**: :func:`studio.calibration.geometric.pipeline.calibrate_session` — distortion model
  chosen on held-out views, outlier views rejected, stereoCalibrate links and one bundle
  adjustment of all cameras (intrinsics included) and board poses;
- **plain OpenCV**: per camera ``cv2.calibrateCamera`` with its default 5-term model (k1 k2 p1
  p2 k3) on every view, no held-out selection, no outlier rejection; per pair
  ``cv2.stereoCalibrate`` (``CALIB_FIX_INTRINSIC``) on the pair's common views.

Figures per camera: reprojection RMS (px), held-out RMS (px, 4 contiguous blocks of views),
focal and principal-point error, and mrcal's projection difference (pixels of a 32 × 18 grid over
the whole image unprojected by the true model to 0.7 m, reprojected by the estimate after the
best rotation between the two, px RMS). Per pair: baseline error (mm), relative rotation error
(deg), board corners triangulated by the pair vs the board's geometry (mm RMS), vertical disparity
of the corners after rectification (:func:`studio.reconstruct.rectify.rectify_pair`, px RMS).
Studio only: every camera's pose in the rig frame vs the truth (deg, mm). Results:
``benchmarks/results/geometric.json``.

    python benchmarks/bench_geometric.py                     # demo preset (960 × 540), 30 + 20 flashes
    python benchmarks/bench_geometric.py --preset tiny --keep /tmp/geo-tiny
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
import warnings
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

sys.path.insert(0, str(Path(__file__).parent))
from _common import save  # noqa: E402

from studio.calibration.geometric.extrinsics import ExtrinsicsResult, pair_check  # noqa: E402
from studio.calibration.geometric.intrinsics import reprojection_rms  # noqa: E402
from studio.calibration.geometric.pipeline import calibrate_session, detect_session  # noqa: E402
from studio.reconstruct.cameras import Camera, StereoPair  # noqa: E402
from studio.reconstruct.rectify import rectify_pair  # noqa: E402
from studio.session import Session  # noqa: E402
from studio.sync import sync_session  # noqa: E402
from studio.synth.presets import PRESETS  # noqa: E402
from studio.synth.synthesize import synthesize  # noqa: E402
from studio.synth.truth import GroundTruth  # noqa: E402

TARGETS = {"reprojection_rms_px": 0.15, "focal_error_pct": 0.1, "projection_diff_px": 0.1,
           "baseline_error_mm": 0.1, "relative_rotation_deg": 0.02, "triangulation_rms_mm": 0.05,
           "vertical_disparity_px": 0.1}
FOLDS = 4


def _rot_deg(Ra, Rb) -> float:
    return float(np.degrees(np.linalg.norm(Rotation.from_matrix(Ra @ Rb.T).as_rotvec())))


def projection_difference(K_t, d_t, K_e, d_e, size, depth_mm: float = 700.0) -> float:
    """mrcal's projection difference (px RMS over a grid of the whole image): true unprojection to
    ``depth_mm``, the best rotation, the estimate's projection."""
    w, h = size
    gx, gy = np.meshgrid(np.linspace(0, w - 1, 32), np.linspace(0, h - 1, 18))
    px = np.stack([gx.ravel(), gy.ravel()], axis=1)
    rays = cv2.undistortPoints(px.reshape(-1, 1, 2), K_t, d_t).reshape(-1, 2)
    P = np.c_[rays, np.ones(len(rays))] * depth_mm

    def res(r):
        q, _ = cv2.projectPoints(P, r, np.zeros(3), K_e, d_e)
        return (q.reshape(-1, 2) - px).ravel()

    sol = least_squares(res, np.zeros(3))
    e = sol.fun.reshape(-1, 2)
    return float(np.sqrt(np.mean(np.sum(e ** 2, axis=1))))


def plain_intrinsics(dets, size):
    obj = [d.object_points.astype(np.float32) for d in dets]
    img = [d.image_points.astype(np.float32).reshape(-1, 1, 2) for d in dets]
    rms, K, dist, _, _ = cv2.calibrateCamera(obj, img, size, None, None)
    sq, n = 0.0, 0
    for block in np.array_split(np.arange(len(dets)), FOLDS):
        train = [i for i in range(len(dets)) if i not in set(block)]
        _, Kf, df, _, _ = cv2.calibrateCamera([obj[i] for i in train], [img[i] for i in train], size, None, None)
        for i in block:
            e = reprojection_rms(dets[i], Kf, df)
            sq += e * e * dets[i].n
            n += dets[i].n
    return float(rms), K, dist.ravel(), float(np.sqrt(sq / n))


def vertical_disparity(left: Camera, right: Camera, dets_l, dets_r) -> float:
    rect = rectify_pair(StereoPair(left.pair, left, right))
    ys = []
    for v in sorted(set(dets_l) & set(dets_r)):
        ids, il, ir = np.intersect1d(dets_l[v].ids, dets_r[v].ids, return_indices=True)
        if len(ids) < 4:
            continue
        yl = cv2.undistortPoints(dets_l[v].image_points[il].reshape(-1, 1, 2), left.K, left.dist,
                                 R=rect.R1, P=rect.P1).reshape(-1, 2)[:, 1]
        yr = cv2.undistortPoints(dets_r[v].image_points[ir].reshape(-1, 1, 2), right.K, right.dist,
                                 R=rect.R2, P=rect.P2).reshape(-1, 2)[:, 1]
        ys.append(yl - yr)
    y = np.concatenate(ys)
    return float(np.sqrt(np.mean(y ** 2)))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--preset", default="demo", choices=sorted(PRESETS))
    ap.add_argument("--board-frames", type=int, default=30, help="flashes of each pair's sweep")
    ap.add_argument("--rig-frames", type=int, default=20, help="flashes of the rig-wide sweep")
    ap.add_argument("--keep", type=Path, help="keep (and reuse) the virtual shoot here")
    ap.add_argument("--seed", type=int, default=1)
    a = ap.parse_args()
    warnings.simplefilter("ignore", UserWarning)   # nominal tone curves: no radiometric calibration here
    tmp = None
    out = a.keep or Path(tmp := tempfile.mkdtemp(prefix="geo-bench-"))
    figures: dict = {"preset": a.preset, "seed": a.seed, "board_frames": a.board_frames, "rig_frames": a.rig_frames,
                     "targets": TARGETS}
    try:
        if not (out / "session" / "session.json").exists():
            t0 = time.perf_counter()
            p = replace(PRESETS[a.preset], frames=1, chart_frames=1, board_frames=a.board_frames,
                        rig_board_frames=a.rig_frames)
            synthesize(None, out, p, expressions=["neutral"], seed=a.seed, force=True)
            figures["render_s"] = round(time.perf_counter() - t0, 1)
        session = Session.open(out / "session")
        truth = GroundTruth(out / "truth")
        boards = [b.recording for b in session.manifest.calibration.boards]
        t0 = time.perf_counter()
        sync_session(None, session, boards)
        figures["sync_s"] = round(time.perf_counter() - t0, 1)
        t0 = time.perf_counter()
        views = detect_session(None, session)
        figures["detect_s"] = round(time.perf_counter() - t0, 1)
        t0 = time.perf_counter()
        run = calibrate_session(None, session, views=views, save=False)
        figures["solve_s"] = round(time.perf_counter() - t0, 1)
        if run.errors:
            print("errors:", run.errors)
        ex: ExtrinsicsResult = run.extrinsics
        ref = ex.reference
        cams = {}
        plain = {}
        for cam, g in run.geometries.items():
            T = truth.camera(cam)
            size = g.size
            dets = [d for d in views.detections[cam].values() if d.ok]
            p_rms, p_K, p_d, p_held = plain_intrinsics(dets, size)
            plain[cam] = (p_K, p_d)
            R_t = T.R @ truth.camera(ref).R.T
            t_t = T.t - R_t @ truth.camera(ref).t
            cams[cam] = {
                "studio": {"model": g.provenance["distortion_model"], "views_used": len(g.views_used),
                           "views_rejected": len(g.views_rejected), "rms_px": g.rms_px,
                           "heldout_px": run.intrinsics[cam].heldout_px,
                           "focal_error_pct": 100 * (g.K[0, 0] / T.K[0, 0] - 1),
                           "fy_error_pct": 100 * (g.K[1, 1] / T.K[1, 1] - 1),
                           "focal_sigma_pct": 100 * g.sigma["fx"] / T.K[0, 0],
                           "principal_point_error_px": float(np.hypot(g.K[0, 2] - T.K[0, 2], g.K[1, 2] - T.K[1, 2])),
                           "projection_diff_px": projection_difference(T.K, T.dist, g.K, g.dist, size),
                           "rotation_error_deg": _rot_deg(g.R, R_t),
                           "translation_error_mm": float(np.linalg.norm(g.t - t_t))},
                "opencv": {"views_used": len(dets), "rms_px": p_rms, "heldout_px": p_held,
                           "focal_error_pct": 100 * (p_K[0, 0] / T.K[0, 0] - 1),
                           "fy_error_pct": 100 * (p_K[1, 1] / T.K[1, 1] - 1),
                           "principal_point_error_px": float(np.hypot(p_K[0, 2] - T.K[0, 2], p_K[1, 2] - T.K[1, 2])),
                           "projection_diff_px": projection_difference(T.K, T.dist, p_K, p_d, size)}}
        pairs = {}
        for k, (lc, rc) in session.manifest.rig.pairs().items():
            l, r = lc.id, rc.id
            if l not in run.geometries or r not in run.geometries:
                continue
            tl, tr = truth.camera(l), truth.camera(r)
            base_t = float(np.linalg.norm(tl.centre - tr.centre))
            rel_t = tr.R @ tl.R.T
            gl, gr = run.geometries[l], run.geometries[r]
            s_pc = next(p for p in run.pairs if p.left == l)
            cl = Camera(l, gl.K, gl.dist, gl.R, gl.t, gl.size, k, "left")
            cr = Camera(r, gr.K, gr.dist, gr.R, gr.t, gr.size, k, "right", True)
            studio = {"baseline_error_mm": s_pc.baseline_mm - base_t,
                      "relative_rotation_deg": _rot_deg(gr.R @ gl.R.T, rel_t),
                      "triangulation_rms_mm": s_pc.triangulation_rms_mm,
                      "vertical_disparity_px": vertical_disparity(cl, cr, views.detections[l], views.detections[r])}
            # plain OpenCV: stereoCalibrate on the pair's common views with its own intrinsics fixed
            common = sorted(set(views.detections[l]) & set(views.detections[r]))
            obj, pl, pr = [], [], []
            for v in common:
                ids, il, ir = np.intersect1d(views.detections[l][v].ids, views.detections[r][v].ids, return_indices=True)
                if len(ids) >= 6:
                    obj.append(views.detections[l][v].object_points[il].astype(np.float32))
                    pl.append(views.detections[l][v].image_points[il].astype(np.float32).reshape(-1, 1, 2))
                    pr.append(views.detections[r][v].image_points[ir].astype(np.float32).reshape(-1, 1, 2))
            (Kl, dl), (Kr, dr) = plain[l], plain[r]
            out_s = cv2.stereoCalibrate(obj, pl, pr, Kl, dl, Kr, dr, gl.size, flags=cv2.CALIB_FIX_INTRINSIC)
            R_lr, T_lr = out_s[5], out_s[6].ravel()
            px = ExtrinsicsResult(l, {l: np.eye(3), r: R_lr}, {l: np.zeros(3), r: T_lr}, {}, {}, {}, [])
            p_pc = pair_check(l, r, px, views.detections, {l: (Kl, dl), r: (Kr, dr)})
            pl_cam = Camera(l, Kl, dl, np.eye(3), np.zeros(3), gl.size, k, "left")
            pr_cam = Camera(r, Kr, dr, R_lr, T_lr, gr.size, k, "right", True)
            opencv = {"baseline_error_mm": p_pc.baseline_mm - base_t,
                      "relative_rotation_deg": _rot_deg(R_lr, rel_t),
                      "triangulation_rms_mm": p_pc.triangulation_rms_mm,
                      "vertical_disparity_px": vertical_disparity(pl_cam, pr_cam, views.detections[l],
                                                                  views.detections[r])}
            pairs[f"pair{k}"] = {"studio": studio, "opencv": opencv, "baseline_true_mm": base_t}
        figures.update(cameras=cams, pairs=pairs, rig_rms_px=ex.rms_total, links=ex.links,
                       errors=run.errors)

        def agg(section, method, key, fn=lambda v: float(np.max(np.abs(v)))):
            vals = [x[method][key] for x in section.values() if key in x[method]]
            return fn(vals) if vals else float("nan")

        rms = lambda v: float(np.sqrt(np.mean(np.square(v))))  # noqa: E731
        summary = {}
        for method in ("studio", "opencv"):
            summary[method] = {
                "reprojection_rms_px (max)": agg(cams, method, "rms_px"),
                "heldout_px (max)": agg(cams, method, "heldout_px"),
                "focal_error_pct (RMS fx,fy)": rms([x[method][k] for x in cams.values() for k in ("focal_error_pct", "fy_error_pct")]),
                "focal_error_pct (max)": agg(cams, method, "focal_error_pct"),
                "principal_point_error_px (max)": agg(cams, method, "principal_point_error_px"),
                "projection_diff_px (median)": agg(cams, method, "projection_diff_px", lambda v: float(np.median(v))),
                "projection_diff_px (max)": agg(cams, method, "projection_diff_px"),
                "baseline_error_mm (max)": agg(pairs, method, "baseline_error_mm"),
                "relative_rotation_deg (max)": agg(pairs, method, "relative_rotation_deg"),
                "triangulation_rms_mm (max)": agg(pairs, method, "triangulation_rms_mm"),
                "vertical_disparity_px (max)": agg(pairs, method, "vertical_disparity_px")}
        summary["studio"]["rig rotation error deg (max)"] = agg(cams, "studio", "rotation_error_deg")
        summary["studio"]["rig translation error mm (max)"] = agg(cams, "studio", "translation_error_mm")
        summary["studio"]["focal sigma % (median)"] = agg(cams, "studio", "focal_sigma_pct", lambda v: float(np.median(v)))
        summary["studio"]["models"] = sorted({x["studio"]["model"] for x in cams.values()})
        figures["summary"] = summary
        print(f"{'figure':<36} {'studio':>10} {'OpenCV':>10}")
        for key in summary["studio"]:
            sv, ov = summary["studio"][key], summary["opencv"].get(key, "")
            fmt = lambda x: (f"{x:10.4f}" if isinstance(x, float) else f"{str(x):>10}")  # noqa: E731
            print(f"{key:<36} {fmt(sv)} {fmt(ov) if ov != '' else '':>10}")
        for k in ("render_s", "sync_s", "detect_s", "solve_s"):
            if k in figures:
                print(f"{k}: {figures[k]}")
        save("geometric", figures)
    finally:
        if tmp:
            shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
