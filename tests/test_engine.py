"""The engine runs jobs on worker threads with progress, cancel and error reporting."""

import threading
import time

import pytest

from studio.engine import Cancelled, Engine, JobState, run_inline


def _count(ctx, n, delay=0.0):
    for i in range(n):
        if delay:
            time.sleep(delay)
        ctx.progress((i + 1) / n, f"item {i + 1}/{n}")
    return threading.current_thread().name


def test_job_runs_off_the_calling_thread_and_reports_progress():
    engine = Engine(max_workers=2)
    seen = []
    job = engine.create(_count, 50, 0.002)
    job.progressed.connect(lambda f, m: seen.append((f, m)))
    engine.start(job)
    worker_name = job.result(timeout=10)
    engine.shutdown()
    assert worker_name.startswith("studio-engine")
    assert job.state is JobState.DONE
    fractions = [f for f, _ in seen]
    assert fractions == sorted(fractions) and fractions[-1] == 1.0
    assert seen[-1][1] == "item 50/50"


def test_cancel_stops_a_running_job_at_its_next_checkpoint():
    """Cancellation is observed by the running job (at its next progress call), not waited out:
    asserted by what the job did, not by a wall-clock limit (a loaded machine stretches those)."""
    engine = Engine()
    running, items = threading.Event(), []

    def endless(ctx):
        while True:   # only a cancel ends it
            items.append(1)
            running.set()
            ctx.progress(0.5, f"item {len(items)}")
            time.sleep(0.001)

    job = engine.submit(endless)
    assert running.wait(30)
    job.cancel()
    assert job.wait(30)                      # a hang guard, not a speed limit
    seen = len(items)
    assert job.state is JobState.CANCELLED
    time.sleep(0.05)
    assert len(items) == seen                # it stopped: nothing ran after the cancel was seen
    with pytest.raises(Cancelled):
        job.result()
    engine.shutdown()


def test_pending_job_cancelled_before_start_never_runs():
    engine = Engine(max_workers=1)
    blocker = engine.submit(_count, 30, 0.01)
    ran = []
    pending = engine.submit(lambda ctx: ran.append(1))
    pending.cancel()
    blocker.result(5)
    pending.wait(5)
    engine.shutdown()
    assert pending.state is JobState.CANCELLED and ran == []


def test_failure_is_reported_with_message_and_traceback():
    failures = []

    def boom(ctx):
        ctx.progress(0.5, "half")
        raise ValueError("bad texture")

    engine = Engine()
    job = engine.create(boom)
    job.failed.connect(lambda msg, tb: failures.append((msg, tb)))
    engine.start(job)
    job.wait(5)
    engine.shutdown()
    assert job.state is JobState.FAILED
    assert failures[0][0] == "ValueError: bad texture"
    assert "raise ValueError" in failures[0][1]
    with pytest.raises(ValueError, match="bad texture"):
        job.result()


def _run_collecting(fn):
    engine = Engine(max_workers=1)
    seen = []
    job = engine.create(fn)
    job.progressed.connect(lambda f, m: seen.append((round(f, 6), m)))
    engine.start(job)
    job.result(10)
    engine.shutdown()
    return job, seen


def test_subrange_maps_stage_progress_onto_the_parent_range():
    def staged(ctx):
        a, b = ctx.subrange(0.0, 0.25), ctx.subrange(0.25, 1.0)
        a.progress(1.0, "stage a")
        time.sleep(0.06)  # past the throttle interval so each emission is seen
        b.progress(0.5, "stage b")
        time.sleep(0.06)
        b.progress(1.0, "stage b done")
        return 7

    job, seen = _run_collecting(staged)
    assert job.result() == 7
    assert seen == [(0.25, "stage a"), (0.625, "stage b"), (1.0, "stage b done")]


def test_progress_is_throttled_but_the_final_update_always_arrives():
    def chatty(ctx):
        for i in range(20000):
            ctx.progress(i / 20000)
        ctx.progress(1.0, "done")

    job, seen = _run_collecting(chatty)
    assert job.state is JobState.DONE
    assert 1 <= len(seen) < 200  # 20,001 calls, a handful of emissions
    assert seen[-1] == (1.0, "done")


def test_run_inline_runs_on_the_calling_thread():
    job = run_inline(_count, 3)
    assert job.result() == threading.current_thread().name


def test_every_context_is_a_progress_and_none_becomes_a_null_one():
    from studio.engine import CancelOnly, NullProgress, Progress, as_progress, run_inline

    seen = []
    job = run_inline(lambda ctx: seen.append(ctx) or isinstance(ctx.subrange(0, 0.5), Progress))
    assert job.result() is True and isinstance(seen[0], Progress)
    null = as_progress(None)
    assert isinstance(null, NullProgress) and isinstance(null, Progress)
    null.progress(0.5, "nowhere")
    assert not null.cancel_requested


def test_cancel_only_passes_cancel_through_and_drops_progress():
    from studio.engine import CancelOnly, Engine, Cancelled

    engine = Engine(max_workers=1)
    reports, started = [], threading.Event()

    def step(ctx):
        helper = CancelOnly(ctx)
        started.set()
        while True:
            helper.subrange(0.2, 0.4).progress(0.5, "not shown")
            time.sleep(0.005)

    job = engine.submit(step)
    job.progressed.connect(lambda f, m: reports.append(m))
    assert started.wait(10)
    job.cancel()
    with pytest.raises(Cancelled):
        job.result(10)
    assert "not shown" not in reports
    engine.shutdown()
