"""Time saved by the session's measurement cache (studio.calibration.cache, issue 14 §1).

On one virtual shoot, in one run: the radiometric calibration (:func:`studio.calibration.pipeline.calibrate_session`)
and the geometric calibration's board detection (:func:`studio.calibration.geometric.pipeline.detect_session`)
each timed uncached (cache folder removed: decode, detect, write the entries), then cached twice
(nothing decoded), and the results compared bit for bit. The geometric step's solve after the
detection is not cached (it is what a supervisor re-runs) and not timed here.
Results: ``benchmarks/results/measurement_cache.json``.

    python benchmarks/bench_measurement_cache.py [--preset tiny] [--keep DIR]
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from _common import save  # noqa: E402

from studio.calibration.cache import CACHE_DIR  # noqa: E402
from studio.calibration.geometric.pipeline import detect_session  # noqa: E402
from studio.calibration.pipeline import calibrate_session  # noqa: E402
from studio.session import Session  # noqa: E402
from studio.sync import sync_session  # noqa: E402
from studio.synth.presets import PRESETS  # noqa: E402
from studio.synth.synthesize import synthesize  # noqa: E402


def _timed(fn):
    t0 = time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--preset", default="tiny", choices=sorted(PRESETS))
    ap.add_argument("--keep", type=Path, help="keep (and reuse) the virtual shoot here")
    a = ap.parse_args()
    tmp = None
    out = a.keep or Path(tmp := tempfile.mkdtemp(prefix="cache-bench-"))
    try:
        if not (out / "session" / "session.json").exists():
            synthesize(None, out, replace(PRESETS[a.preset], frames=1), expressions=["neutral"], seed=1)
        root = out / "session"
        session = Session.open(root)
        boards = [b.recording for b in session.manifest.calibration.boards]
        sync_session(None, session, boards)
        cache = root / CACHE_DIR
        results = {"preset": a.preset}

        shutil.rmtree(cache, ignore_errors=True)
        cold, first = _timed(lambda: calibrate_session(None, root, save=False))
        warm = [_timed(lambda: calibrate_session(None, root, save=False))[0] for _ in range(2)]
        again = calibrate_session(None, root, save=False)
        same = all(np.array_equal(first.calibrations[c].patches.code, again.calibrations[c].patches.code, equal_nan=True)
                   and np.array_equal(first.calibrations[c].curves, again.calibrations[c].curves, equal_nan=True)
                   for c in first.calibrations)
        results["radiometric"] = {"cameras": len(first.calibrations), "uncached_s": round(cold, 2),
                                  "cached_s": round(min(warm), 2), "saved_s": round(cold - min(warm), 2),
                                  "speedup": round(cold / min(warm), 1), "identical": bool(same)}

        shutil.rmtree(cache / "board", ignore_errors=True)
        cold, views = _timed(lambda: detect_session(None, Session.open(root)))
        warm = [_timed(lambda: detect_session(None, Session.open(root)))[0] for _ in range(2)]
        again = detect_session(None, Session.open(root))
        same = all(np.array_equal(d.image_points, again.detections[c][v].image_points, equal_nan=True)
                   for c, ds in views.detections.items() for v, d in ds.items())
        n_views = sum(len(d) for d in views.detections.values())
        results["board_detection"] = {"views": n_views, "uncached_s": round(cold, 2), "cached_s": round(min(warm), 2),
                                      "saved_s": round(cold - min(warm), 2), "speedup": round(cold / min(warm), 1),
                                      "identical": bool(same)}
        results["cache_bytes"] = sum(p.stat().st_size for p in cache.rglob("*.npz"))
        save("measurement_cache", results)
        for k in ("radiometric", "board_detection"):
            r = results[k]
            print(f"{k}: uncached {r['uncached_s']} s, cached {r['cached_s']} s "
                  f"(saves {r['saved_s']} s, ×{r['speedup']}); identical: {r['identical']}")
        print(f"cache: {results['cache_bytes'] / 1024:.0f} KiB")
    finally:
        if tmp:
            shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
