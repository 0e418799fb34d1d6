"""Print the markdown tables of benchmarks/results/stereo.json (for the README and docs)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

path = Path(sys.argv[1] if len(sys.argv) > 1 else Path(__file__).parent / "results" / "stereo.json")
r = json.loads(path.read_text())
print("| case (role) | matcher | per pair median / p95 (mm) | mesh median / p95 (mm) | mesh after the 1st flash | coverage | s/flash |")
print("| --- | --- | --- | --- | --- | --- | --- |")
names = {"sgm-spline": "studio", "opencv-sgbm": "SGBM"}
for name, c in r["cases"].items():
    for m, x in c["methods"].items():
        a = x["mesh_after_first_flash"]
        print(f"| {name} ({c['role']}, {len(c['flashes'])} flashes) | {names[m]} | {x['pairs']['median']:.3f} / "
              f"{x['pairs']['p95']:.2f} | {x['mesh']['median']:.3f} / {x['mesh']['p95']:.2f} | "
              f"{a['median']:.3f} / {a['p95']:.2f} | {x['coverage']:.3f} | {x['seconds_per_flash_median']:.1f} |")
if "speed" in r:
    s = r["speed"]
    print()
    print(f"speed (load average {s['load_average_before'][0]:.1f} → {s['load_average_after'][0]:.1f}):")
    for m in ("sgm-spline", "opencv-sgbm"):
        print(f"  {names[m]}: first flash {s[m]['first_flash_s']:.1f} s ({s[m].get('first_flash_cpu_s', float('nan')):.1f} CPU s), "
              f"next {s[m]['next_flash_s']:.1f} s ({s[m].get('next_flash_cpu_s', float('nan')):.1f} CPU s), {s[m]['breakdown_s']}")
