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


def timed_run(root: Path, executor, label: str, flashes: str | None = None) -> dict:
    """One forced reconstruction of the take (or of its parts holding ``flashes``) on ``executor``:
    wall seconds, load, per-task costs."""
    from studio.app import pipeline

    before = load1()
    t0 = time.perf_counter()
    report = pipeline.run(None, root, only="reconstruct", force=True, executor=executor,
                          take="neutral" if flashes else None, flashes=flashes)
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


def _noop(*_args) -> int:
    return 0


def serial_costs(root: Path, n: int = 200) -> dict:
    """The per-task costs that are serial on a farm, measured: the scheduler's round trip of a
    no-op task on a 2-worker LocalCluster (submitted together, as the pipeline does), and the
    client's ledger write of a finished part (:func:`studio.app.pipeline._record`, the real one,
    on a ledger of ``n`` parts)."""
    from distributed import wait

    from studio.app import pipeline
    from studio.app.dask_executor import DaskExecutor

    ex = DaskExecutor.local(2)
    try:
        ex.client.run(_noop)
        t0 = time.perf_counter()
        wait([ex.client.submit(_noop, i, pure=False) for i in range(n)])
        sched = (time.perf_counter() - t0) / n
    finally:
        ex.close()
    t0 = time.perf_counter()
    for i in range(n):
        pipeline._record(root, {"bench": {"take": {"key": "k", "state": "partial", "parts": {f"{i}:{i + 1}": "now"}}}})
    record = (time.perf_counter() - t0) / n
    return {"scheduler_s_per_task": round(sched, 4), "ledger_write_s_per_task": round(record, 4)}


def simulate(task_s: float, n_tasks: int, workers: int, fixed_s: float, serial_s: float, bytes_per_task: float,
             storage_bytes_s: float) -> float:
    """Wall seconds of ``n_tasks`` equal parts on ``workers``: rounds of ``workers`` parts, each
    its compute time ``task_s`` plus its fixed cost on the worker ``fixed_s`` (opening the session,
    the rectifications) plus its read from the shared storage, which the ``min(workers, n)`` parts
    running at once share (bandwidth ``storage_bytes_s``); the serial per-task work (scheduler,
    the client's ledger write: ``serial_s``) overlaps the compute but cannot go faster than one
    task at a time."""
    import math

    concurrent = min(workers, n_tasks)
    read_s = bytes_per_task * concurrent / storage_bytes_s
    compute = math.ceil(n_tasks / workers) * (task_s + fixed_s + read_s)
    return max(compute, n_tasks * serial_s) + serial_s


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--flashes", type=int, default=16)
    ap.add_argument("--part", type=int, default=2, help="flash numbers per part (task)")
    ap.add_argument("--work", default="/tmp/studio-bench-farm")
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--only-flashes", metavar="A:B", help="reconstruct the parts holding these flashes only")
    ap.add_argument("--no-local", action="store_true", help="skip the in-process run")
    ap.add_argument("--model-only", action="store_true",
                    help="re-use the timed runs of results/bench_farm.json; measure the serial costs and model again")
    args = ap.parse_args()

    from studio.app import pipeline_steps
    from studio.app.dask_executor import DaskExecutor
    from studio.app.executor import LocalExecutor

    pipeline_steps.PART_FLASHES = args.part
    work = Path(args.work)
    root = prepare(work, args.flashes)
    runs = json.loads((Path(__file__).parent / "results" / "bench_farm.json").read_text())["runs"] if args.model_only else []
    video_bytes = sum(p.stat().st_size for p in (root / "takes").rglob("*.mp4"))   # the take's eight videos
    copy = work / "run"
    if args.model_only and not copy.exists():
        shutil.copytree(root, copy)
    for rep in range(0 if args.model_only else args.repeat):
        shutil.rmtree(copy, ignore_errors=True)
        shutil.copytree(root, copy)
        _warm()
        if not args.no_local:
            runs.append(timed_run(copy, LocalExecutor(), "local (this process, numba 2 threads)", args.only_flashes))
        for n in (1, 2):
            t0 = time.perf_counter()
            ex = DaskExecutor.local(n)
            start = time.perf_counter() - t0
            warm = ex.client.run(_warm)
            r = timed_run(copy, ex, f"LocalCluster {n} worker{'s' if n > 1 else ''}", args.only_flashes)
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
          f"{one['load_before']}/{two['load_before']}); " + ", ".join(f"{k} {v['wall_s']:.1f} s" for k, v in best.items()))
    # the farm model, fed by what was measured; the storage bandwidth is an assumption, stated
    serial = serial_costs(work / "run")
    serial_s = serial["scheduler_s_per_task"] + serial["ledger_write_s_per_task"]
    fixed_s = max(overhead - serial_s, 0.0)
    model = {"task_s": round(task_s, 2), "flashes_per_task": args.part, "fixed_s_per_task": round(fixed_s, 3),
             **serial, "bytes_per_task": int(video_bytes / max(args.flashes / args.part, 1)), "storage_bytes_s": 1.0e9}
    print(f"per task: {task_s:.1f} s compute, {fixed_s:.2f} s fixed on the worker, scheduler "
          f"{serial['scheduler_s_per_task'] * 1000:.1f} ms, ledger write {serial['ledger_write_s_per_task'] * 1000:.1f} ms")
    take = 3000 // args.part   # a 100 s take at 30 flashes per second, in parts of args.part
    sim = {w: round(simulate(model["task_s"], take, w, fixed_s, serial_s, model["bytes_per_task"],
                             model["storage_bytes_s"]), 1) for w in (1, 2, 10, 50, 100)}
    print("simulated 3000-flash take: " + ", ".join(f"{w} workers {s:.0f} s ({sim[1] / s:.1f}×)" for w, s in sim.items()))
    save("bench_farm", {"flashes": args.only_flashes or args.flashes, "part_flashes": args.part, "runs": runs,
                        "speedup_2_vs_1": round(speedup, 3), "model": model,
                        "simulated_3000_flash_take_s": sim})


if __name__ == "__main__":
    main()
