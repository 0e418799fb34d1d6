"""Benchmark the virtual rig: wall time and peak memory of `studio synth` per preset.

Each run is a fresh subprocess (so peak RSS is that run's alone), writing to a temporary folder
that is removed afterwards unless --keep is given. Targets (issue 3): tiny ≤ 60 s, demo ≤ 10 min
on a 2-core machine; hd streams frame by frame (peak memory ≤ 4 GB whatever the take length —
compare two take lengths with --frames).

    python benchmarks/synth_presets.py tiny demo
    python benchmarks/synth_presets.py hd --expression joy --frames 30 --frames 90
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

CHILD = r"""
import json, resource, sys, time
from studio.synth.synthesize import synthesize
args = json.loads(sys.argv[1])
t0 = time.perf_counter()
r = synthesize(None, args["out"], args["preset"], frames=args["frames"], expressions=args["expressions"],
               seed=args["seed"], calibration=args["calibration"])
peak_kib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
size = sum(p.stat().st_size for p in __import__("pathlib").Path(args["out"]).rglob("*") if p.is_file())
videos = sum(p.stat().st_size for p in (r.session).rglob("*.mp4"))
print(json.dumps({"preset": r.preset, "seconds": round(time.perf_counter() - t0, 1),
                  "peak_rss_mb": round(peak_kib / 1024), "frames_written": r.frames_written,
                  "takes": r.takes, "output_mb": round(size / 2**20), "videos_mb": round(videos / 2**20)}))
"""


def run(preset: str, frames: int | None, expressions: list[str] | None, seed: int, calibration: bool,
        keep: Path | None) -> dict:
    with tempfile.TemporaryDirectory(prefix=f"synth-{preset}-") as tmp:
        out = keep / f"{preset}-{frames or 'default'}" if keep else Path(tmp) / "out"
        args = {"out": str(out), "preset": preset, "frames": frames, "expressions": expressions,
                "seed": seed, "calibration": calibration}
        proc = subprocess.run([sys.executable, "-c", CHILD, json.dumps(args)], capture_output=True, text=True)
        if proc.returncode:
            raise SystemExit(f"{preset} failed:\n{proc.stderr}")
        return json.loads(proc.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("presets", nargs="+", choices=["tiny", "demo", "hd"])
    ap.add_argument("--frames", type=int, action="append", help="frames per take (repeat to compare lengths)")
    ap.add_argument("--expression", action="append", help="takes (default: the preset's)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-calibration", action="store_true")
    ap.add_argument("--keep", type=Path, help="keep the outputs in this folder")
    a = ap.parse_args()
    for preset in a.presets:
        for frames in a.frames or [None]:
            result = run(preset, frames, a.expression, a.seed, not a.no_calibration, a.keep)
            print(json.dumps(result), flush=True)


if __name__ == "__main__":
    main()
