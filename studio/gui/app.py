"""Create the QApplication and the main window."""

from __future__ import annotations

import sys

import pyqtgraph as pg
from PySide6.QtWidgets import QApplication


_collector = None


def make_app(argv: list[str] | None = None) -> QApplication:
    """Return the running QApplication or create one, with the studio's pyqtgraph defaults and
    the cyclic garbage collection moved to the GUI thread."""
    app = QApplication.instance() or QApplication(argv if argv is not None else sys.argv[:1])
    app.setApplicationName("studio")
    app.setOrganizationName("six-primary-studio")
    # Row-major images (our arrays are (rows, cols)). Curves not antialiased (pyqtgraph's own
    # default): antialiased strokes and fills made the review panel's camera switch ≈ 30 % more
    # GUI-thread time (the stall profiler, tests/stall_profile.py) for lines 1-3 px wide that look
    # the same at screen size (docs/app.md, before/after screenshots).
    pg.setConfigOptions(imageAxisOrder="row-major", antialias=False)
    if _collector is None:
        _collect_on_the_gui_thread()
    return app


def _collect_on_the_gui_thread() -> None:
    """Cyclic garbage collection from now on only on the GUI thread (studio.gui.collector)."""
    global _collector
    from studio.gui.collector import GuiThreadCollector

    _collector = GuiThreadCollector()


def collect_garbage() -> None:
    """A full collection now, on the GUI thread: for moments when a pause does not matter (a
    window closed, a test about to measure) — a closed main window's Qt objects are destroyed
    here instead of in whatever collection comes next (one took 320 ms)."""
    import gc

    gc.collect()


def run_gui(setup=None) -> int:
    """Open the main window, call ``setup(window)`` if given, and run the event loop."""
    from studio.gui.main_window import MainWindow

    app = make_app()
    window = MainWindow()
    # load (or, on a first run, compile) the numerical kernels while the user looks around
    window.engine_bridge.submit(lambda ctx: _warm(ctx), name="prepare numerical kernels")
    if setup is not None:
        setup(window)
    window.show()
    _screenshot_from_env(app, window)
    return app.exec()


def _screenshot_from_env(app: QApplication, window) -> None:
    """``STUDIO_SCREENSHOT=PATH[:SECONDS]``: save the window as a PNG after SECONDS (default 8)
    of the event loop running, then close it as a user would (jobs cancelled, layout saved) and
    quit — how ``packaging/smoke`` sees that a built bundle's GUI really opens (under a virtual X
    server; the picture is looked at, not only its size)."""
    import os

    spec = os.environ.get("STUDIO_SCREENSHOT")
    if not spec:
        return
    path, _, secs = spec.partition(":")
    from PySide6.QtCore import QTimer

    def shoot():
        ok = window.grab().save(path)
        print(f"studio: screenshot {'saved to ' + path if ok else 'could not be saved to ' + path}",
              file=sys.stderr)
        window.close()
        app.exit(0 if ok else 1)

    QTimer.singleShot(int(float(secs or 8) * 1000), shoot)


def _warm(ctx) -> float:
    from studio.app.warmup import warm_up

    return warm_up(ctx.progress)
