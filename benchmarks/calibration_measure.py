"""Benchmark the chart measurement (issue 5 §1) on a virtual shoot: per camera and chart, whether
mcc finds the chart, how far its corners are from the truth, the patch code error against the
true camera, the time per camera; and the multispectral radiance and light errors.

The shoot is the preset's calibration captures with a one-frame neutral take (the takes are not
used); ``--keep DIR`` keeps (and reuses) it. Results go to ``benchmarks/results/calibration_measure.json``.

    python benchmarks/calibration_measure.py                 # demo preset: 960 × 540
    python benchmarks/calibration_measure.py --preset tiny
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
sys.path.insert(0, str(Path(__file__).parents[1] / "tests" / "calibration"))
from _common import RESULTS, machine  # noqa: E402
import calibration_truth as T  # noqa: E402  (the ground-truth predictions the tests use)

from studio.calibration import CalibrationInputError, measure_camera, measure_multispectral  # noqa: E402
from studio.core import library  # noqa: E402
from studio.session import Session  # noqa: E402
from studio.core.charts import CHART_NAMES  # noqa: E402
from studio.synth.presets import PRESETS  # noqa: E402
from studio.synth.synthesize import synthesize  # noqa: E402
from studio.synth.truth import GroundTruth  # noqa: E402


def shoot(preset: str, seed: int, folder: Path) -> tuple[Path, float | None]:
    if (folder / "session" / "session.json").is_file():
        return folder, None  # reused
    p = replace(PRESETS[preset], frames=1, board_frames=1)
    t = time.perf_counter()
    synthesize(None, folder, p, expressions=["neutral"], seed=seed, force=True)
    return folder, time.perf_counter() - t


def measure(folder: Path) -> dict:
    s, gt = Session.open(folder / "session"), GroundTruth(folder / "truth")
    out: dict = {"cameras": {}}
    for name in CHART_NAMES:
        rows, corner_err, code_err = {}, [], []
        for cam in [c.id for c in s.manifest.rig.cameras]:
            t = time.perf_counter()
            try:
                m = measure_camera(s, cam, name)
            except CalibrationInputError as exc:
                rows[cam] = {"found": False, "error": str(exc), "seconds": round(time.perf_counter() - t, 3)}
                continue
            dt = time.perf_counter() - t
            ce = np.linalg.norm(m.detection.corners - T.corners(gt, name, cam), axis=1)
            pe = np.abs(m.codes[m.ok] - T.codes(gt, name, cam)[m.ok])
            corner_err.append(ce)
            code_err.append(pe.ravel())
            rows[cam] = {"found": True, "seconds": round(dt, 3), "corner_err_px_max": round(float(ce.max()), 3),
                         "code_err_median": round(float(np.median(pe)), 5), "ok_patches": int(m.ok.sum()),
                         "flags": {f: m.flags.count(f) for f in set(m.flags)}, "cost": round(m.detection.cost, 4)}
        ce, pe = np.concatenate(corner_err), np.concatenate(code_err)
        secs = [r["seconds"] for r in rows.values()]
        out[name] = {"found": sum(r["found"] for r in rows.values()), "cameras": len(rows),
                     "corner_err_px_median": round(float(np.median(ce)), 3),
                     "corner_err_px_max": round(float(ce.max()), 3),
                     "code_err_median": round(float(np.median(pe)), 5),
                     "code_err_p95": round(float(np.percentile(pe, 95)), 5),
                     "seconds_per_camera_median": round(float(np.median(secs)), 3),
                     "seconds_per_camera_max": round(float(np.max(secs)), 3)}
        out["cameras"][name] = rows
        t = time.perf_counter()
        r = measure_multispectral(s, name)
        dt = time.perf_counter() - t
        true = T.multispectral_radiance(gt, name)
        k = np.sum(r.radiance[r.ok] * true[r.ok]) / np.sum(true[r.ok] ** 2)
        rel = np.abs(r.radiance[r.ok] / (k * true[r.ok]) - 1)
        light = np.abs(r.light / library.illuminant(gt.data["rig"]["illuminant"]) - 1)
        out[name]["multispectral"] = {"seconds": round(dt, 3), "detection": r.detection.method,
                                      "radiance_rel_err_median": round(float(np.median(rel)), 5),
                                      "radiance_rel_err_p95": round(float(np.percentile(rel, 95)), 5),
                                      "light_rel_err_max": round(float(light.max()), 5)}
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--preset", default="demo", choices=sorted(PRESETS))
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--keep", type=Path, help="keep (and reuse) the virtual shoot in this folder")
    a = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="cal-measure-") as tmp:
        folder, synth_s = shoot(a.preset, a.seed, a.keep or Path(tmp))
        result = {"preset": a.preset, "seed": a.seed, "machine": machine(),
                  "synth_seconds": None if synth_s is None else round(synth_s, 1), **measure(folder)}
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "calibration_measure.json").write_text(json.dumps(result, indent=1) + "\n")
    summary = {k: v for k, v in result.items() if k not in ("cameras", "machine")}
    print(json.dumps(summary, indent=1))


if __name__ == "__main__":
    main()
