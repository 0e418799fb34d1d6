"""Run an engine job from the command line with a progress bar; Ctrl-C cancels it cleanly."""

from __future__ import annotations

import sys
import threading
from typing import Any, Callable

from tqdm import tqdm

from studio.engine import Cancelled, Engine


def run_with_progress(fn: Callable[..., Any], *args: Any, desc: str = "", quiet: bool = False,
                      **kwargs: Any) -> Any:
    """Submit ``fn(ctx, *args, **kwargs)`` to a one-worker engine and render its progress.

    Returns the job's result; re-raises its exception. On Ctrl-C the job is cancelled and
    :class:`KeyboardInterrupt` propagates once it has stopped (so nothing is left half-written).
    """
    engine = Engine(max_workers=1)
    bar = tqdm(total=1000, desc=desc, unit="‰", disable=quiet or not sys.stderr.isatty() and quiet,
               bar_format="{desc}: {percentage:3.0f}%|{bar}| {elapsed}<{remaining} {postfix}",
               file=sys.stderr)
    lock = threading.Lock()

    def on_progress(fraction: float, message: str) -> None:
        with lock:
            bar.n = int(fraction * 1000)
            if message:
                bar.set_postfix_str(message, refresh=False)
            bar.refresh()

    job = engine.submit(fn, *args, name=desc or None, **kwargs)
    job.progressed.connect(on_progress)
    try:
        while not job.wait(0.1):
            pass
    except KeyboardInterrupt:
        job.cancel()
        job.wait(30)
        bar.close()
        engine.shutdown()
        raise
    bar.close()
    engine.shutdown(cancel=False)
    try:
        return job.result()
    except Cancelled:
        raise KeyboardInterrupt from None
