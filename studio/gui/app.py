"""Create the QApplication and the main window."""

from __future__ import annotations

import sys

import pyqtgraph as pg
from PySide6.QtWidgets import QApplication


_collector = None


def make_app(argv: list[str] | None = None) -> QApplication:
    """Return the running QApplication or create one, with the studio's pyqtgraph defaults and
    the cyclic garbage collection moved to the GUI thread."""
    global _collector
    app = QApplication.instance() or QApplication(argv if argv is not None else sys.argv[:1])
    app.setApplicationName("studio")
    app.setOrganizationName("six-primary-studio")
    # Row-major images (our arrays are (rows, cols)), antialiased curves.
    pg.setConfigOptions(imageAxisOrder="row-major", antialias=True)
    if _collector is None:
        # Why: Python's cyclic collector runs in whichever thread happens to allocate. When an
        # engine worker (decoding a JSON, say) triggers it, it frees the Qt wrappers of closed
        # widgets (pyqtgraph items are full of cycles) on that worker: Qt objects destroyed off
        # their thread, and a lock-order deadlock between shiboken and the GIL that froze the
        # whole suite in CI (GUI thread waiting for the GIL in a timer slot, worker holding it
        # inside json.loads). pyqtgraph's collector turns automatic collection off and collects
        # from a GUI-thread timer with the same generation thresholds; every 100 ms keeps each
        # collection small (a worker allocates few objects in that time).
        from pyqtgraph.util.garbage_collector import GarbageCollector

        _collector = GarbageCollector(interval=0.1)
    return app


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
    return app.exec()


def _warm(ctx) -> float:
    from studio.app.warmup import warm_up

    return warm_up(ctx.progress)
