"""The farm: a take's reconstruction on a Dask LocalCluster of 2 worker processes vs 1 (issue 14 §2).

    nice -n 10 .venv/bin/python benchmarks/bench_farm.py [--flashes 16] [--part 2] [--work DIR] [--repeat 2]

Prepares once (in ``--work``, default /tmp/studio-bench-farm): a tiny virtual shoot with a take of
``--flashes`` flashes, calibrated by ``studio run --until "calibrate geometric"``. Then, on copies,
the ``reconstruct`` step (``pipeline.run(only="reconstruct", force=True)``) in parts of ``--part``
flashes, on 1 worker and on 2 (each worker one process, one thread, numba/OpenCV 1 thread), with
the workers warmed first (the studio imported and its kernels loaded from the on-disk cache:
:mod:`studio.reconstruct.warmup`) — the cold start is reported apart. The in-process local run
(both cores through numba's threads) is the baseline the farm must not lose to.

The load average (1 min) is read before and after each timed run: the machine is shared; a run
at a load above the core count is marked and should be repeated. The per-task costs measured here
feed :func:`simulate`, the farm model of the README (Farm): list scheduling of the parts on W
workers plus the scheduler's per-task overhead, the client's serial gather, and the storage
bandwidth the workers share.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import shutil
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

from _common import save  # noqa: E402


def prepare(work: Path, flashes: int) -> Path:
    """The calibrated session (rendered and calibrated once; reused while it exists)."""
    root = work / f"shoot-{flashes}" / "session"
    done = work / f"shoot-{flashes}" / "calibrated"
    if done.exists():
        return root
    from studio.app import pipeline, pipeline_steps  # noqa: F401
    from studio.synth.presets import PRESETS
    from studio.synth.synthesize import synthesize

    shutil.rmtree(root.parent, ignore_errors=True)
    t0 = time.perf_counter()
    synthesize(None, root.parent, dataclasses.replace(PRESETS["tiny"], frames=flashes, chart_frames=4, board_frames=12,
                                                      rig_board_frames=10), expressions=["neutral"], seed=3)
    print(f"rendered in {time.perf_counter() - t0:.0f} s", flush=True)
    t0 = time.perf_counter()
    report = pipeline.run(None, root, until="calibrate geometric")
    if report.failed:
        raise SystemExit(f"calibration failed: {report.failed}")
    print(f"calibrated in {time.perf_counter() - t0:.0f} s", flush=True)
    done.write_text("")
    return root


def load1() -> float:
    return round(os.getloadavg()[0], 2)


def _warm() -> float:
    t0 = time.perf_counter()
    from studio.reconstruct.warmup import warm_up_reconstruction

    warm_up_reconstruction()
    return time.perf_counter() - t0


def timed_run(root: Path, executor, label: str) -> dict:
    """One forced reconstruction of the take on ``executor``: wall seconds, load, per-task costs."""
    from studio.app import pipeline

    before = load1()
    t0 = time.perf_counter()
    report = pipeline.run(None, root, only="reconstruct", force=True, executor=executor)
    wall = time.perf_counter() - t0
    if report.failed:
        raise SystemExit(f"{label}: {report.failed}")
    tasks = [{"part": t["part"], "seconds_in_task": t["result"].get("seconds"),
              "worker": t["result"].get("_worker", {}).get("pid"),
              "compiled": t["result"].get("_worker", {}).get("compiled")} for t in report.tasks]
    out = {"label": label, "wall_s": round(wall, 2), "load_before": before, "load_after": load1(), "tasks": tasks,
           "sum_task_s": round(sum(t["seconds_in_task"] or 0 for t in tasks), 2)}
    print(f"{label}: {wall:.1f} s wall (tasks {out['sum_task_s']:.1f} s), load {before} → {out['load_after']}",
          flush=True)
    return out


def simulate(task_s: float, n_tasks: int, workers: int, serial_s: float, bytes_per_task: float,
             storage_bytes_s: float) -> float:
    """Wall seconds of ``n_tasks`` equal parts on ``workers``: rounds of ``workers`` parts, each
    its compute time plus its read from the shared storage, which the ``min(workers, n)`` parts
    running at once share (bandwidth ``storage_bytes_s``); the per-task work outside the task
    (scheduler, transfer, the client's ledger write: ``serial_s``) is taken as serial — a
    pessimistic bound — and overlaps the compute."""
    import math

    concurrent = min(workers, n_tasks)
    read_s = bytes_per_task * concurrent / storage_bytes_s
    compute = math.ceil(n_tasks / workers) * (task_s + read_s)
    return max(compute, n_tasks * serial_s) + serial_s


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--flashes", type=int, default=16)
    ap.add_argument("--part", type=int, default=2, help="flash numbers per part (task)")
    ap.add_argument("--work", default="/tmp/studio-bench-farm")
    ap.add_argument("--repeat", type=int, default=1)
    args = ap.parse_args()

    from studio.app import pipeline_steps
    from studio.app.dask_executor import DaskExecutor
    from studio.app.executor import LocalExecutor

    pipeline_steps.PART_FLASHES = args.part
    work = Path(args.work)
    root = prepare(work, args.flashes)
    runs = []
    video_bytes = sum(p.stat().st_size for p in (root / "takes").rglob("*.mp4"))   # the take's eight videos
    for rep in range(args.repeat):
        copy = work / "run"
        shutil.rmtree(copy, ignore_errors=True)
        shutil.copytree(root, copy)
        _warm()
        runs.append(timed_run(copy, LocalExecutor(), "local (this process, numba 2 threads)"))
        for n in (1, 2):
            t0 = time.perf_counter()
            ex = DaskExecutor.local(n)
            start = time.perf_counter() - t0
            warm = ex.client.run(_warm)
            r = timed_run(copy, ex, f"LocalCluster {n} worker{'s' if n > 1 else ''}")
            r.update(workers=n, cluster_start_s=round(start, 2), warm_s={k: round(v, 2) for k, v in warm.items()})
            ex.close()
            runs.append(r)
    best = {}
    for r in runs:
        best[r["label"]] = min(best.get(r["label"], r), r, key=lambda x: x["wall_s"])
    one, two = best["LocalCluster 1 worker"], best["LocalCluster 2 workers"]
    speedup = one["wall_s"] / two["wall_s"]
    n_tasks = len(one["tasks"])
    task_s = one["sum_task_s"] / n_tasks
    overhead = max(one["wall_s"] - one["sum_task_s"], 0.0) / n_tasks   # submission, transfer, recording
    print(f"2 workers vs 1: {speedup:.2f}× ({one['wall_s']:.1f} s → {two['wall_s']:.1f} s; load "
          f"{one['load_before']}/{two['load_before']}); local in-process {best[runs[0]['label']]['wall_s']:.1f} s")
    # the farm model, fed by what was measured; the storage bandwidth is an assumption, stated
    model = {"task_s": round(task_s, 2), "flashes_per_task": args.part, "serial_s_per_task": round(overhead, 3),
             "bytes_per_task": int(video_bytes / max(args.flashes / args.part, 1)), "storage_bytes_s": 1.0e9}
    take = 3000 // args.part   # a 100 s take at 30 flashes per second, in parts of args.part
    sim = {w: round(simulate(model["task_s"], take, w, model["serial_s_per_task"], model["bytes_per_task"],
                             model["storage_bytes_s"]), 1) for w in (1, 2, 10, 50, 100)}
    print("simulated 3000-flash take: " + ", ".join(f"{w} workers {s:.0f} s ({sim[1] / s:.1f}×)" for w, s in sim.items()))
    save("bench_farm", {"flashes": args.flashes, "part_flashes": args.part, "runs": runs,
                        "speedup_2_vs_1": round(speedup, 3), "model": model,
                        "simulated_3000_flash_take_s": sim})


if __name__ == "__main__":
    main()
